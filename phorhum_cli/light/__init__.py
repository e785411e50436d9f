"""Illumination: estimate the code l from a photo, light files, relighting with s(n, l)."""
from .code import LIGHT_FORMAT, estimate_light, load_light, rotate_about_vertical, save_light, scene_square
from .relight import relight_colours, relight_result_dir, shade_normals, turntable

__all__ = ["LIGHT_FORMAT", "estimate_light", "load_light", "relight_colours", "relight_result_dir",
           "rotate_about_vertical", "save_light", "scene_square", "shade_normals", "turntable"]
