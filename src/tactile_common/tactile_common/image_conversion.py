"""sensor_msgs/Image <-> numpy conversion, written once for every package.

Handles the encodings a TacTip camera or the simulation produces (mono8,
mono16, bgr8, rgb8, bgra8, rgba8), row padding (``step`` larger than
``width * channels * itemsize``) and byte order (``is_bigendian``).
Errors are ``ImageConversionError`` with a message that says what is wrong,
so nodes can reject a bad frame, count it and keep running.
"""

from __future__ import annotations

import sys

import numpy as np

# encoding -> (numpy dtype, channels)
ENCODINGS = {
    'mono8': (np.uint8, 1),
    '8UC1': (np.uint8, 1),
    'mono16': (np.uint16, 1),
    '16UC1': (np.uint16, 1),
    'bgr8': (np.uint8, 3),
    'rgb8': (np.uint8, 3),
    '8UC3': (np.uint8, 3),
    'bgra8': (np.uint8, 4),
    'rgba8': (np.uint8, 4),
}


class ImageConversionError(ValueError):
    """A message or array that cannot be converted; the text says why."""


def image_to_numpy(msg) -> np.ndarray:
    """Return the pixels of a sensor_msgs/Image as an array (H, W) or (H, W, C).

    The result is a copy in native byte order, independent of ``msg.data``.
    """
    if msg.encoding not in ENCODINGS:
        raise ImageConversionError(
            f'unsupported encoding {msg.encoding!r}; supported: {", ".join(sorted(ENCODINGS))}'
        )
    dtype, channels = ENCODINGS[msg.encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise ImageConversionError(f'empty image: {width}x{height}')
    itemsize = np.dtype(dtype).itemsize
    row_bytes = width * channels * itemsize
    if step < row_bytes:
        raise ImageConversionError(
            f'step {step} is smaller than one row ({width} px x {channels} ch x {itemsize} B = '
            f'{row_bytes} B)'
        )
    data = msg.data
    buffer = (
        data
        if isinstance(data, (bytes, bytearray, memoryview))
        else np.asarray(data, dtype=np.uint8)
    )
    raw = np.frombuffer(buffer, dtype=np.uint8)
    if raw.size < step * height:
        raise ImageConversionError(
            f'data has {raw.size} B, expected step {step} x height {height} = {step * height} B'
        )
    rows = raw[: step * height].reshape(height, step)[:, :row_bytes]
    wire_dtype = np.dtype(dtype).newbyteorder('>' if msg.is_bigendian else '<')
    pixels = np.ascontiguousarray(rows).view(wire_dtype).astype(dtype, copy=False)
    pixels = (
        pixels.reshape(height, width, channels) if channels > 1 else pixels.reshape(height, width)
    )
    return np.array(pixels, copy=True)


def numpy_to_image(array: np.ndarray, encoding: str, stamp=None, frame_id: str = ''):
    """Build a sensor_msgs/Image from an array, packed rows, native byte order."""
    from sensor_msgs.msg import Image

    if encoding not in ENCODINGS:
        raise ImageConversionError(
            f'unsupported encoding {encoding!r}; supported: {", ".join(sorted(ENCODINGS))}'
        )
    dtype, channels = ENCODINGS[encoding]
    array = np.asarray(array)
    expected_ndim = 2 if channels == 1 else 3
    if array.ndim != expected_ndim or (channels > 1 and array.shape[2] != channels):
        shape = '(H, W)' if channels == 1 else f'(H, W, {channels})'
        raise ImageConversionError(f'{encoding} needs shape {shape}, got {array.shape}')
    if array.dtype != dtype:
        raise ImageConversionError(
            f'{encoding} needs dtype {np.dtype(dtype).name}, got {array.dtype}'
        )
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise ImageConversionError(f'empty image: shape {array.shape}')
    msg = Image()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(array.shape[0]), int(array.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = int(sys.byteorder == 'big')
    msg.step = msg.width * channels * array.itemsize
    msg.data = np.ascontiguousarray(array).tobytes()
    return msg


def to_mono8(pixels: np.ndarray, encoding: str) -> np.ndarray:
    """Reduce converted pixels of any supported encoding to one 8-bit gray channel."""
    if pixels.ndim == 2:
        return (pixels >> 8).astype(np.uint8) if pixels.dtype == np.uint16 else pixels
    # ITU-R BT.601 luma weights, in the channel order of the encoding.
    # 8UC3 carries no channel order; OpenCV, which writes it, means BGR.
    bgr = encoding.startswith('bgr') or encoding == '8UC3'
    weights = np.array([0.114, 0.587, 0.299]) if bgr else np.array([0.299, 0.587, 0.114])
    gray = pixels[..., :3].astype(np.float32) @ weights.astype(np.float32)
    return np.clip(gray + 0.5, 0, 255).astype(np.uint8)
