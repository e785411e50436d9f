"""Person detection and training-framed square crops (MediaPipe Pose + segmentation)."""
from .crop import CropResult, crop_from_person, crop_people, crop_person, crop_window, save_crop
from .people import Person, detect_people

__all__ = ["CropResult", "Person", "crop_from_person", "crop_people", "crop_person", "crop_window",
           "detect_people", "save_crop"]
