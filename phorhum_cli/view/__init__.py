"""``viewer.html``: a self-contained, offline page to orbit a reconstruction in a browser."""
from .html import VIEWER_NAME, ViewerMeshes, build_page, find_meshes, write_viewer

__all__ = ["VIEWER_NAME", "ViewerMeshes", "build_page", "find_meshes", "write_viewer"]
