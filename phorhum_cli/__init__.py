"""phorhum: one photo of a dressed person to a complete 3D human (PHORHUM, CVPR 2022).

The Python API mirrors the command line; the CLI is a thin layer over these functions.
"""
__version__ = "0.1.0"

__all__ = ["__version__", "reconstruct", "load_model"]


def __getattr__(name: str):
    # Lazy imports keep ``import phorhum_cli`` (and ``phorhum --help``) fast.
    if name == "reconstruct":
        from .pipeline import reconstruct
        return reconstruct
    if name == "load_model":
        from .io.checkpoints import load_model
        return load_model
    raise AttributeError(name)
