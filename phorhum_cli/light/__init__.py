"""Illumination: estimate the code l from a photo, light files, SH9 fits of s(n, l), relighting."""
from .code import (LIGHT_FORMAT, estimate_light, load_light, rotate_about_vertical, save_fitted_light, save_light,
                   scene_square)
from .relight import relight_colours, relight_result_dir, shade_normals, turntable
from .sh9 import SH9_CONVENTION, eval_sh9, fibonacci_sphere, fit_sh9

__all__ = ["LIGHT_FORMAT", "SH9_CONVENTION", "estimate_light", "eval_sh9", "fibonacci_sphere", "fit_sh9",
           "load_light", "relight_colours", "relight_result_dir", "rotate_about_vertical", "save_fitted_light",
           "save_light", "scene_square", "shade_normals", "turntable"]
