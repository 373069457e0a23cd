"""Machinery shared by the trainings: run folders (:mod:`.runs`), epoch loops (:mod:`.loops`),
losses (:mod:`.losses`), detection metrics (:mod:`.metrics`) and timing (:mod:`.timing`)."""
