"""The studies behind ``evaluate.py``: each module has ``add_arguments(parser)`` and ``run(args)``."""
