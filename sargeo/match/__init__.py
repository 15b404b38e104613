"""Tie-point measurement between overlapping SAR scenes, guided by the geometry.

East- and west-flying strips look at the terrain from opposite sides, so their radar-geometry
patches differ by more than a shift (range is flipped, foreshortening differs). Matching is
therefore done on *ortho-projected* patches: for a candidate ground point X on the DEM, each
scene's image is resampled (``cv2.remap``) onto the same small north-up map grid around X with
that scene's (POS or refined) sensor model. What remains between two such patches is the
relative positioning error of the two orientations, a near-constant ground shift, which
normalised cross-correlation (``cv2.matchTemplate``) measures:

1. coarse: multi-looked patches at a few metres spacing, searched over the ground shift the POS
   uncertainty allows (``search_radius``), with correlation and peak-ratio thresholds;
2. fine: patches at the finer scene's ground pixel size, re-centred on the current shift and
   re-correlated until the sub-pixel peak offset vanishes (the final peak sits on a node, where
   a parabola fit has no bias);
3. back-matching: the other scene's template, resampled at the found position, must find the
   reference patch at zero offset.

A measurement is the reference scene's predicted image position of X and, in every other scene,
that scene's image position of X + shift (on the DEM). Log-amplitude with a box filter tames
the speckle. Tracks are then checked against the geometry: per (reference, scene) pair the
differences between measured and predicted positions must follow a smooth (affine or
quadratic) field of the image coordinates, fitted by RANSAC with an explicit seed; measurements
off it are rejected.
"""

from __future__ import annotations

from ..io.image import ImageSource  # noqa: F401
from .block import BlockMatch, geometric_inliers, match_block, match_scenes  # noqa: F401
from .candidates import (MAX_GRID_NODES, Candidates, grid_candidates,  # noqa: F401
                         grid_extent, grid_nodes, known_candidates)
from .options import MatchOptions, View  # noqa: F401
from .pair import PairMatch, match_one  # noqa: F401
from .patch import Local, correlate, ortho_patch, patch_lut  # noqa: F401
