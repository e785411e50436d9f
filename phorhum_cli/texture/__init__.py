"""UV atlases of the albedo field: decimate, unwrap (xatlas), rasterise, query, dilate, export."""
from .bake import (BakedMesh, bake_albedo, bake_mesh_file, bake_result_dir, model_albedo_fn,
                   read_result_dir, write_textured)

__all__ = ["BakedMesh", "bake_albedo", "bake_mesh_file", "bake_result_dir", "model_albedo_fn",
           "read_result_dir", "write_textured"]
