"""8-bit image transfer: batches whose images leave the DataLoader workers as bytes and become floats on the device.

A training batch at 128x416 carries four float32 images, 10 of its 17 MB, and turning 8-bit pixels into augmented
floats is about half of a cached sample's CPU in the worker (docs/benchmarks.md, "8-bit transfer"). With
``transfer_8bit`` (``SyntheticDataModule``; on in ``conf/data/synthetic.yaml``) the training loader instead yields
each image as the camera's bytes, ``(B, 3, H, W)`` uint8, and the sample's photometric augmentation as an affine
colour map, ``colour_matrix`` (B, 3, 3) and ``colour_offset`` (B, 3). :func:`finish_images` makes the images of the
batch contract from them, ``clip(A (k / 255) + b, 0, 1)`` as float32 in [0, 1], wherever the batch is: the
datamodules call it in ``on_after_batch_transfer`` (``SplitDataModule``: after Lightning's copy to the GPU, so the
copy is 4x smaller and the arithmetic runs there), and ``SelfSupGeoModule.training_step`` once more for a bare
DataLoader passed to ``fit`` (a no-op on finished batches). Code that iterates such a loader itself calls it on
each batch.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

__all__ = ["COLOUR_MATRIX", "COLOUR_OFFSET", "apply_colour_map", "finish_images", "is_image_key"]

COLOUR_MATRIX, COLOUR_OFFSET = "colour_matrix", "colour_offset"


def is_image_key(key: str) -> bool:
    """Whether batch key ``key`` names a camera image (``image``, ``image_stereo``, ``image_prev``, ...)."""
    return key == "image" or key.startswith("image_")


def apply_colour_map(x: torch.Tensor, A: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``clip(A x + b, 0, 1)`` per pixel: images (..., 3, H, W), A (..., 3, 3), b (..., 3), a new tensor.

    Written as separate products and sums in a fixed order, ``((A_c0 x_0 + A_c1 x_1) + A_c2 x_2) + b_c``, each
    rounded once: a matrix product (numpy's or torch's BLAS) may fuse and reorder them differently on different
    CPUs, and the dataset's float path and :func:`finish_images` must agree bit for bit on any machine (an AMD EPYC
    showed one-ulp differences between numpy's and torch's 3x3 products).
    """
    A, b = A.to(x)[..., None, None], b.to(x)[..., None, None]  # (..., 3, 3, 1, 1), (..., 3, 1, 1)
    # Column j of A times channel j, for the three output channels at once: seven operations on whole images.
    y = A[..., :, 0, :, :] * x[..., 0:1, :, :]
    y += A[..., :, 1, :, :] * x[..., 1:2, :, :]
    y += A[..., :, 2, :, :] * x[..., 2:3, :, :]
    y += b
    return y.clamp_(0.0, 1.0)


def finish_images(batch: Mapping[str, torch.Tensor]) -> Mapping[str, torch.Tensor]:
    """The batch with every 8-bit image as a float32 image in [0, 1], its colour map applied and removed.

    ``x = k / 255`` (correctly rounded, as the dataset's float path), then, if the batch carries ``colour_matrix``
    A and ``colour_offset`` b (one per sample), ``clip(A x + b, 0, 1)`` per pixel. A batch without 8-bit images or
    colour keys comes back as it is (the same object), so calling this on any batch is safe. Works with or without
    a batch dimension: images (..., 3, H, W), A (..., 3, 3), b (..., 3).

    Raises:
        ValueError: a colour map without its other half, or one given with no 8-bit image to apply it to.
    """
    eight_bit = [k for k, v in batch.items() if is_image_key(k) and torch.is_tensor(v) and v.dtype == torch.uint8]
    has_colour = COLOUR_MATRIX in batch or COLOUR_OFFSET in batch
    if not eight_bit and not has_colour:
        return batch
    if has_colour and not (COLOUR_MATRIX in batch and COLOUR_OFFSET in batch):
        raise ValueError(f"a batch with a colour map needs both {COLOUR_MATRIX!r} and {COLOUR_OFFSET!r}; it has "
                         f"only {COLOUR_MATRIX if COLOUR_MATRIX in batch else COLOUR_OFFSET!r}")
    if has_colour and not eight_bit:
        raise ValueError(f"the batch carries a colour map but no 8-bit image to apply it to (keys: {', '.join(batch)})")
    out = dict(batch)
    A, b = out.pop(COLOUR_MATRIX, None), out.pop(COLOUR_OFFSET, None)
    for key in eight_bit:
        x = out[key].float().div_(255.0)
        out[key] = x if A is None else apply_colour_map(x, A, b)
    return out
