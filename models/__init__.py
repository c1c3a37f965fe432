"""DETR door-status detection: model, checkpoints, training (imports nothing of ours).

    from models import Detector, Sample
    det = Detector.load("gd.pt"); det.predict(rgb)   # -> list[Detection]
"""
from models.config import CONFIGS, DetrConfig, ModelError
from models.data import Sample, load_coco_folder
from models.detector import Detection, Detector

__all__ = ["CONFIGS", "DetrConfig", "ModelError", "Sample", "load_coco_folder", "Detection", "Detector"]
