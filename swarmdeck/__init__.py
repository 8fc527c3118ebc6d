"""swarmdeck: train and compare multi-UAV path planners under incomplete information.

The science lives here: the batched environment (`swarmdeck.env`), the learners and the
classical planner. It imports nothing from the server (backend, workers, db).
"""

__version__ = "0.1.0"
