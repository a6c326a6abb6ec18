"""Image observations large enough for the ``Cnn*`` policies: the ``image_scale`` option of the image envs.

The views of ColorChoice (5 x 5 RGB) and MetaFetch (a 15 x 3 beam) are a few cells wide, and SB3's
``NatureCNN`` needs at least 36 x 36 pixels. With ``image_scale=k`` such an env repeats each cell
``k x k`` times and emits SB3's image convention, ``uint8`` in ``[0, 255]``: SB3 then normalises the
image, and transposes a channel-last one, as it does for Atari frames, so ``MemoryPPO("CnnLstmPolicy",
env)`` runs with its defaults. The pixels hold the same information as the float view
(``round(255 v)``); ``image_scale=None`` (the default) keeps the float view.

>>> view = np.array([[[0.0, 0.5], [1.0, 0.0]]], dtype=np.float32)  # [1, 2, 2], channel first
>>> scale_image(view, 2, (1, 2))[0]
array([[  0,   0, 128, 128],
       [  0,   0, 128, 128],
       [255, 255,   0,   0],
       [255, 255,   0,   0]], dtype=uint8)
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces


def check_image_scale(image_scale: int | None) -> int | None:
    """``image_scale`` as an int >= 1 or None; a ``ValueError`` for anything else."""
    if image_scale is None:
        return None
    if isinstance(image_scale, bool) or not isinstance(image_scale, (int, np.integer)) or image_scale < 1:
        raise ValueError(f"image_scale must be None (the float view) or an integer >= 1 (pixels per cell), got {image_scale!r}")
    return int(image_scale)


def scaled_image_space(view_space: spaces.Box, image_scale: int, axes: tuple[int, int]) -> spaces.Box:
    """The ``uint8`` space of :func:`scale_image` for views of ``view_space`` (values in ``[0, 1]``).

    :param view_space: the float view's space.
    :param image_scale: pixels per cell along each of ``axes``.
    :param axes: the height and width axes of the view (``(0, 1)`` channel last, ``(1, 2)`` channel first).
    """
    shape = [image_scale * n if axis in axes else n for axis, n in enumerate(view_space.shape)]
    return spaces.Box(0, 255, tuple(shape), dtype=np.uint8)


def scale_image(view: np.ndarray, image_scale: int, axes: tuple[int, int]) -> np.ndarray:
    """``view`` (floats in ``[0, 1]``) as a ``uint8`` image, each cell repeated ``image_scale`` times along ``axes``."""
    image = np.rint(view * 255.0).astype(np.uint8)
    return image.repeat(image_scale, axis=axes[0]).repeat(image_scale, axis=axes[1])
