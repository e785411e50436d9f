"""Configuration of the synthetic training-data generator (``phorhum synth``)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from phorhum_cli.config import check as _check
from phorhum_cli.data import HDRI_DIR

TEST_HDRIS: tuple[str, ...] = ("blender_world_courtyard.exr", "polyhaven_studio_small_03_1k.exr",
                               "polyhaven_venice_sunset_1k.hdr")
"""Environment maps reserved for the test split (by file name); train never sees them."""

SPLIT_CODES = {"train": 1, "test": 2}
"""Seed-stream prefix of each split: subjects of different splits come from disjoint streams
and carry disjoint ids (``train-S-i`` vs ``test-S-i``)."""

FORMAT = "phorhum-synth/1"


@dataclass(frozen=True)
class SynthConfig:
    """What ``phorhum synth`` generates. Example i depends only on (split, seed, i, sizes)."""

    out: Path = Path("data/train")
    """Dataset folder (created); holds dataset.json and shard-XXXX/ex-XXXXXX.npz."""
    count: int = 1000
    """Number of examples in the dataset (all shards together)."""
    seed: int = 0
    """Dataset seed; example i uses np.random.default_rng([split code, seed, subject, view])."""
    split: str = "train"
    """'train' or 'test'. Test uses the TEST_HDRIS only, train the others."""
    resolution: int = 512
    """Square image size R of every rendered buffer."""
    views_per_subject: int = 1
    """Examples per subject. Train: each view has its own yaw, placement and light; test: the
    views share the camera placement and differ in light only."""
    n_surface: int = 512
    """Points sampled on the visible union surface."""
    n_near: int = 512
    """Points near the surface (Gaussian offsets with the sigmas below)."""
    n_uniform: int = 512
    """Points uniform in camera.box_bounds()."""
    near_sigmas: tuple[float, ...] = (0.01, 0.02, 0.05)
    """Standard deviations (m) of the near-surface offsets; each point picks one at random."""
    hdri_dir: Path = HDRI_DIR
    """Folder of equirectangular environment maps (.exr/.hdr); default: the CC0 set in the package."""
    scenes_dir: Path | None = None
    """Folder of background photos (.jpg); None -> hdri_dir/../scenes when it exists."""
    scene_background_prob: float = 0.25
    """Chance that the background is a crop of a photo instead of the environment map."""
    workers: int = 1
    """Worker processes."""
    shard_index: int = 0
    """This process generates the examples i with i % shard_count == shard_index."""
    shard_count: int = 1
    """Number of shards the dataset is split into across processes/machines."""
    shard_size: int = 1000
    """Examples per shard-XXXX folder."""
    store_mesh: bool = True
    """Store the union surface mesh with each example (needed by the evaluator)."""

    def __post_init__(self) -> None:
        _check(self.count > 0, f"count must be > 0 (got {self.count})")
        _check(self.resolution >= 8, f"resolution must be >= 8 (got {self.resolution})")
        _check(self.split in SPLIT_CODES, f"split must be 'train' or 'test' (got {self.split!r})")
        _check(self.views_per_subject >= 1, f"views-per-subject must be >= 1 (got {self.views_per_subject})")
        _check(min(self.n_surface, self.n_near, self.n_uniform) >= 1, "point counts must be >= 1")
        _check(len(self.near_sigmas) >= 1 and min(self.near_sigmas) > 0, "near_sigmas must be positive")
        _check(self.workers >= 1, f"workers must be >= 1 (got {self.workers})")
        _check(self.shard_count >= 1 and 0 <= self.shard_index < self.shard_count,
               f"shard must be i/n with 0 <= i < n (got {self.shard_index}/{self.shard_count})")
        _check(0.0 <= self.scene_background_prob <= 1.0, "scene_background_prob must be in [0, 1]")
        _check(self.seed >= 0, f"seed must be >= 0 (got {self.seed})")

    @property
    def split_code(self) -> int:
        return SPLIT_CODES[self.split]
