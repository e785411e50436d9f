"""Typed errors. Core code raises these; only ``phorhum_cli.cli`` turns them into exit code 2.

Every message says what was wrong and what to do about it, on one line.
"""


class PhorhumError(Exception):
    """Base of every error a user can cause or fix."""


class InputImageError(PhorhumError):
    """An input image is missing, unreadable, truncated, too small or absurdly large."""


class NoPersonError(PhorhumError):
    """The person detector found nobody in an image."""


class CheckpointError(PhorhumError):
    """A checkpoint is missing, truncated, not a checkpoint, or of another architecture."""


class ConfigError(PhorhumError):
    """A configuration value or a command-line argument is out of range."""


class OutputError(PhorhumError):
    """An output location cannot be written, or writing would overwrite a user's file."""


class DatasetError(PhorhumError):
    """A dataset folder or example is missing or corrupt."""


class MeshError(PhorhumError):
    """A mesh file is missing, unreadable, or has no usable geometry."""


class LightError(PhorhumError):
    """A light file does not parse or has the wrong shape."""
