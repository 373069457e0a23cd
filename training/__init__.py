"""Training: datasets from the simulator, losses, epoch loops, fits, and the agent's training.

This side may read the simulator's state and ground truth (it makes training data); runtime
code (:mod:`policies`) never imports it. ``python train.py <command>`` dispatches here:

- :mod:`.datasets`: perception datasets from the simulator (``train.py dataset``);
- :mod:`.detector`: YOLOv3-tiny's resumable training (``train.py detector``), its loss in
  :mod:`.detector_loss`;
- :mod:`.detector_size`: the detector's input size and mirroring at inference, chosen on
  validation data (``train.py detector-size``);
- :mod:`.sdsn`: the SDSN's resumable training (``train.py sdsn``);
- :mod:`.agent`: the Stable-Baselines3 agent (``train.py agent``);
- :mod:`.controller`: the learned speed controller (``train.py controller``);
- :mod:`.bench`: perception latency and training-step timing (``python -m training.bench``);
- :mod:`.common`: run folders, epoch loops, losses and metrics shared by the fits.
"""
