"""Tiny RGB renderer shared by the bundled envs (``render_mode="rgb_array"``)."""

from __future__ import annotations

import numpy as np

# A fixed palette: index 0 is dark, then distinct colours; values wrap around.
PALETTE = np.array(
    [
        [30, 30, 30],
        [230, 230, 230],
        [220, 60, 60],
        [60, 180, 75],
        [60, 100, 220],
        [240, 200, 40],
        [160, 80, 200],
        [70, 200, 200],
        [240, 130, 40],
        [150, 150, 150],
    ],
    dtype=np.uint8,
)


def grid_to_rgb(grid: np.ndarray, cell: int = 8) -> np.ndarray:
    """Render a 2-D array of small non-negative ints as an (H*cell, W*cell, 3) uint8 image."""
    grid = np.atleast_2d(np.asarray(grid, dtype=np.int64))
    if grid.ndim != 2:
        raise ValueError(f"grid_to_rgb expects a 1-D or 2-D array, got shape {grid.shape}.")
    colours = PALETTE[np.mod(grid, len(PALETTE))]
    return np.repeat(np.repeat(colours, cell, axis=0), cell, axis=1)
