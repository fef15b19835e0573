"""The learning wing, next to :mod:`gspfk.nn` (the networks and their losses):

* :mod:`~gspfk.learning.train` (``gspfk train``) and :mod:`~gspfk.learning.config` (its recipes
  and presets); :mod:`~gspfk.learning.train_platforms` (networks conditioned on the platform);
* :mod:`~gspfk.learning.checkpoint`: checkpoints and weight files (safetensors + JSON, no pickle);
* :mod:`~gspfk.learning.weights`: the shipped weights by name (:func:`~gspfk.learning.weights.load_pretrained`);
* :mod:`~gspfk.learning.optim`: Muon with AdamW; :mod:`~gspfk.learning.metrics`: the paper's metrics.

(The trainer is ``gspfk.learning.train.train``: the module keeps its name here.)
"""

from .config import PRESETS, TrainConfig
from .metrics import pose_errors, pose_metrics
from .weights import PRETRAINED, load_model, load_pretrained

__all__ = ["PRESETS", "PRETRAINED", "TrainConfig", "load_model", "load_pretrained", "pose_errors", "pose_metrics"]
