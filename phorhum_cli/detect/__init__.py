"""Person detection and training-framed square crops (MediaPipe Pose + segmentation)."""
from .crop import CropResult, crop_from_person, crop_group, crop_people, crop_person, crop_window, save_crop
from .group import GroupConfig, GroupResult, Skipped, detect_group
from .people import Person, detect_people

__all__ = ["CropResult", "GroupConfig", "GroupResult", "Person", "Skipped", "crop_from_person", "crop_group",
           "crop_people", "crop_person", "crop_window", "detect_group", "detect_people", "save_crop"]
