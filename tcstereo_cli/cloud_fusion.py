"""Fuse the point clouds of many frames into one: a voxel grid that averages what falls in each cell.

``tcstereo run --ply --ply-frame world`` writes one cloud per frame, all in the world of the
poses. :class:`VoxelFusion` adds them up cloud by cloud: space is cut into cubes of
``voxel_m``; each cube that receives points keeps their sum, the sum of their colours, how
many points and from how many clouds. :meth:`VoxelFusion.result` gives one point per cube,
at the mean position with the mean colour, keeping the cubes that at least ``min_frames``
clouds reached: a surface seen from several frames stays, a flicker of one frame (a stray
match, a moving object) goes.

Memory follows the number of occupied cubes, not the number of clouds: the per-cloud
tallies are merged into the grid whenever they pile up past ``merge_rows`` rows.

The grid spans ``2^20`` cubes on each side of the origin along each axis
(:attr:`VoxelFusion.reach_m`: 20,971.52 m for 2 cm cubes); points beyond it are left out and
counted (:attr:`VoxelFusion.n_beyond`); points with a non-finite coordinate are left out and
counted too (:attr:`VoxelFusion.n_not_finite`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FusedCloud", "VoxelFusion"]

_BITS = 21  # per axis in the packed voxel key: cube indices in [-2^20, 2^20)
_OFFSET = 1 << (_BITS - 1)


@dataclass(frozen=True)
class FusedCloud:
    """The kept voxels of a :class:`VoxelFusion`.

    Attributes:
        points: ``[M, 3]`` float32, the mean position of each voxel's points.
        colors: ``[M, 3]`` uint8 mean colour (rounded), or None when any added cloud had none.
        n_frames: ``[M]`` int64, how many clouds put a point in the voxel.
        n_points: ``[M]`` int64, how many points fell in it.
    """

    points: np.ndarray
    colors: np.ndarray | None
    n_frames: np.ndarray
    n_points: np.ndarray


class VoxelFusion:
    """Accumulates point clouds on a voxel grid (see the module docstring).

    Args:
        voxel_m: side of a voxel, in the clouds' units (metres).
        merge_rows: per-cloud rows held before they are merged into the grid.

    Raises:
        ValueError: ``voxel_m`` not positive and finite (0, negative, inf, nan).
    """

    def __init__(self, voxel_m: float, merge_rows: int = 2_000_000) -> None:
        if not (np.isfinite(voxel_m) and voxel_m > 0):
            raise ValueError(f"VoxelFusion: voxel_m must be positive and finite, got {voxel_m}")
        self.voxel_m = float(voxel_m)
        self.merge_rows = int(merge_rows)
        self.n_clouds = 0
        #: points kept (on the grid), points left out for lying beyond :attr:`reach_m`, and for a
        #: coordinate that is not finite (NaN, inf)
        self.n_kept = 0
        self.n_beyond = 0
        self.n_not_finite = 0
        self.colored = True
        # keys [V] int64, xyz sums [V, 3] f8, colour sums [V, 3] f8, points [V], clouds [V]
        self._grid = _empty()
        self._pending: list[tuple[np.ndarray, ...]] = []

    @property
    def reach_m(self) -> float:
        """How far from the origin, along each axis, the grid holds points: ``2^20`` voxels."""
        return _OFFSET * self.voxel_m

    def add(self, points: np.ndarray, colors: np.ndarray | None = None) -> None:
        """Add one cloud: ``points [N, 3]`` and its ``colors [N, 3]`` uint8 (or None, which drops
        the colour of the fused cloud). Points with non-finite coordinates are skipped and counted
        in :attr:`n_not_finite`; points beyond :attr:`reach_m` of the origin are skipped and
        counted in :attr:`n_beyond`.

        Raises:
            ValueError: shapes that do not fit.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"VoxelFusion.add: expected points [N, 3], got {list(pts.shape)}")
        if colors is None:
            self.colored = False
            col = np.zeros_like(pts)
        else:
            col = np.asarray(colors, dtype=np.float64)
            if col.shape != pts.shape:
                raise ValueError(f"VoxelFusion.add: expected colors {list(pts.shape)}, got {list(col.shape)}")
        finite = np.isfinite(pts).all(axis=1)
        pts, col = pts[finite], col[finite]
        self.n_not_finite += int(len(finite) - len(pts))
        with np.errstate(over="ignore"):  # a tiny voxel_m: a far point's cell overflows to inf, off the grid below
            cell = np.floor(pts / self.voxel_m)
        on_grid = ((cell >= -_OFFSET) & (cell < _OFFSET)).all(axis=1)
        pts, col, cell = pts[on_grid], col[on_grid], cell[on_grid]
        self.n_clouds += 1
        self.n_beyond += int(len(on_grid) - len(pts))
        self.n_kept += len(pts)
        if len(pts) == 0:
            return
        c = cell.astype(np.int64) + _OFFSET
        keys = (c[:, 0] << (2 * _BITS)) | (c[:, 1] << _BITS) | c[:, 2]
        ones = np.ones(len(keys))
        u, xyz, rgb, n_pts, _ = _reduce(keys, pts, col, ones, ones)
        self._pending.append((u, xyz, rgb, n_pts, np.ones(len(u))))  # each voxel counts this cloud once
        if sum(len(t[0]) for t in self._pending) > self.merge_rows:
            self._merge()

    def result(self, min_frames: int = 1) -> FusedCloud:
        """One point per voxel reached by at least ``min_frames`` clouds."""
        self._merge()
        keys, xyz, col, n_pts, n_fr = self._grid
        keep = n_fr >= min_frames
        n = n_pts[keep][:, None]
        colors = np.clip(np.round(col[keep] / n), 0, 255).astype(np.uint8) if self.colored else None
        return FusedCloud((xyz[keep] / n).astype(np.float32), colors, n_fr[keep].astype(np.int64),
                          n_pts[keep].astype(np.int64))

    def _merge(self) -> None:
        if not self._pending:
            return
        parts = [self._grid, *self._pending]
        self._pending = []
        self._grid = _reduce(*(np.concatenate([p[i] for p in parts]) for i in range(5)))


def _empty() -> tuple[np.ndarray, ...]:
    return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0)


def _reduce(keys: np.ndarray, xyz: np.ndarray, col: np.ndarray, n_pts: np.ndarray,
            n_fr: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rows of equal key summed: ``(unique keys [V], xyz sums [V, 3], colour sums [V, 3], point
    counts [V], cloud counts [V])``."""
    u, inv = np.unique(keys, return_inverse=True)

    def total(w: np.ndarray) -> np.ndarray:
        return np.bincount(inv, weights=w, minlength=len(u))

    xyz_sum, col_sum = (np.stack([total(a[:, k]) for k in range(3)], axis=1) for a in (xyz, col))
    return u, xyz_sum, col_sum, total(n_pts), total(n_fr)
