"""Marker detection in one TacTip frame: bright blobs on dark gel, sub-pixel centres.

Pipeline (all OpenCV, one pass over the image):
gray -> optional crop -> optional 2x2 averaging (``downscale``) -> Gaussian pre-blur -> subtract
the local mean (box filter, which flattens uneven LED lighting) -> threshold at ``threshold`` gray
levels above it -> connected components -> shape filter (area, compactness, elongation: rejects
rim glare arcs and noise specks) -> intensity-weighted centroids over each blob's pixels, weighted
by their height above the local mean (sub-pixel, unbiased for a symmetric blob) -> optional
circular mask on those centres (a blob is kept or dropped whole, so a housing arc the circle
crosses is judged as the arc it is, not cut into marker-sized pieces).

The detector never assumes a marker count: it returns every blob that passes
the filters. Choosing the reference set of ``n_markers`` is ``ordering``'s job.

A configuration is saved as a YAML mapping of the field names
(``save_detector_config``, written by ``detect --suggest``) and read back by
``load_detector_config`` (the node's ``detector_file``, ``images_to_dataset
--detector``, ``detect --detector``).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields, replace

import cv2
import numpy as np
import yaml
from tactile_common.atomic_file import write_atomically


@dataclass(frozen=True)
class DetectorConfig:
    """Named detection parameters; the defaults suit a 640x480 TacTip frame."""

    #: Gaussian pre-blur sigma in px (0 = none); suppresses pixel noise before thresholding.
    blur_sigma: float = 1.0
    #: Side of the local-mean window in px (odd, > 2 marker diameters): the lighting baseline.
    block_size: int = 31
    #: A pixel belongs to a marker when it is this many gray levels above the local mean.
    #: Low enough for the dim markers at the rim, high enough to ignore gel texture and noise.
    threshold: float = 8.0
    #: Blob area limits in px (markers at the rim are small; glare patches are big).
    min_area: int = 6
    max_area: int = 1500
    #: Minimum compactness: blob area / area of the ellipse with the blob's intensity-weighted
    #: second moments (a uniform disc is 1, a marker brighter at its centre more; glare arcs
    #: and ragged patches far less).
    min_fill: float = 0.6
    #: Maximum elongation: long / short axis of that ellipse.
    max_aspect: float = 2.5
    #: Region of interest (x, y, width, height) in px, or None for the whole frame.
    crop: tuple[int, int, int, int] | None = None
    #: Circular mask radius as a fraction of half the shorter ROI side (0 = no mask):
    #: drops glare and the housing outside the tip.
    mask_radius: float = 0.0
    #: Mask centre (x, y) in px of the ROI; None = ROI centre.
    mask_center: tuple[float, float] | None = None
    #: True for dark markers on a bright background.
    invert: bool = False
    #: 2 = detect on 2x2-averaged pixels (about 3x faster than 1 = full resolution; the
    #: intensity-weighted centroid survives the averaging: 0.05 px instead of 0.035 px on the
    #: realistic frame). Use 1 for markers under ~5 px across. Sizes above (blur, block,
    #: areas, crop, mask) are always in full-resolution px.
    downscale: int = 2

    def validated(self) -> DetectorConfig:
        """Return self, or raise ValueError saying which parameter is invalid and why."""
        if not (0.0 <= self.blur_sigma <= 10.0):
            raise ValueError(f'blur_sigma must be in [0, 10] px, got {self.blur_sigma}')
        if self.block_size < 3 or self.block_size % 2 == 0:
            raise ValueError(f'block_size must be an odd number >= 3, got {self.block_size}')
        if not (0.0 < self.threshold < 255.0):
            raise ValueError(f'threshold must be in (0, 255) gray levels, got {self.threshold}')
        if self.min_area < 1 or self.max_area < self.min_area:
            raise ValueError(
                f'need 1 <= min_area <= max_area, got {self.min_area}, {self.max_area}'
            )
        if not (0.0 <= self.min_fill <= 1.0):
            raise ValueError(f'min_fill must be in [0, 1], got {self.min_fill}')
        if self.max_aspect < 1.0:
            raise ValueError(f'max_aspect must be >= 1, got {self.max_aspect}')
        if self.crop is not None:
            if (
                len(self.crop) != 4
                or self.crop[0] < 0
                or self.crop[1] < 0
                or self.crop[2] < 1
                or self.crop[3] < 1
            ):
                raise ValueError(
                    f'crop must be (x >= 0, y >= 0, width >= 1, height >= 1), got {self.crop}'
                )
        if not (0.0 <= self.mask_radius <= 2.0):
            raise ValueError(
                f'mask_radius must be in [0, 2] (fraction of half the ROI), got {self.mask_radius}'
            )
        if self.mask_center is not None and len(self.mask_center) != 2:
            raise ValueError(f'mask_center must be (x, y), got {self.mask_center}')
        if self.downscale not in (1, 2):
            raise ValueError(f'downscale must be 1 or 2, got {self.downscale}')
        return self

    def updated(self, **changes) -> DetectorConfig:
        """A validated copy with some fields changed (unknown names raise ValueError)."""
        names = {f.name for f in fields(self)}
        unknown = set(changes) - names
        if unknown:
            raise ValueError(f'unknown detector parameter(s): {", ".join(sorted(unknown))}')
        return replace(self, **changes).validated()


class DetectionError(ValueError):
    """A frame the detector cannot process (wrong type, shape, or smaller than the crop)."""


class MarkerDetector:
    """Finds marker centres in mono8 frames."""

    def __init__(self, config: DetectorConfig | None = None):
        self.config = (config or DetectorConfig()).validated()

    def _roi(self, gray: np.ndarray) -> tuple[np.ndarray, int, int]:
        crop = self.config.crop
        if crop is None:
            return gray, 0, 0
        x, y, w, h = crop
        if x + w > gray.shape[1] or y + h > gray.shape[0]:
            raise DetectionError(
                f'crop {crop} does not fit in a {gray.shape[1]}x{gray.shape[0]} frame'
            )
        return gray[y : y + h, x : x + w], x, y

    def _in_mask(self, cx: np.ndarray, cy: np.ndarray, roi_shape) -> np.ndarray | None:
        """Which blob centres (full-resolution ROI px) lie inside the circular mask; None
        without a mask."""
        cfg = self.config
        if cfg.mask_radius <= 0.0:
            return None
        h, w = roi_shape
        mx, my = cfg.mask_center if cfg.mask_center is not None else ((w - 1) / 2.0, (h - 1) / 2.0)
        return np.hypot(cx - mx, cy - my) <= cfg.mask_radius * min(w, h) / 2.0

    def detect(self, gray: np.ndarray) -> np.ndarray:
        """Return the (M, 2) float64 sub-pixel centres (x, y) in frame px of every marker found."""
        return self.detect_with_areas(gray)[0]

    def detect_with_areas(self, gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres (M, 2) and blob areas (M,) in px."""
        if not isinstance(gray, np.ndarray) or gray.dtype != np.uint8 or gray.ndim != 2:
            raise DetectionError(
                f'expected a 2-D uint8 (mono8) image, got {getattr(gray, "dtype", type(gray))} '
                f'with shape {getattr(gray, "shape", None)}'
            )
        if gray.shape[0] < 3 or gray.shape[1] < 3:
            raise DetectionError(f'image too small: {gray.shape[1]}x{gray.shape[0]}')
        cfg = self.config
        roi, x0, y0 = self._roi(gray)
        roi_shape = roi.shape
        scale = cfg.downscale
        if scale > 1:
            roi = cv2.resize(
                roi, (roi.shape[1] // scale, roi.shape[0] // scale), interpolation=cv2.INTER_AREA
            )
        if cfg.invert:
            roi = cv2.bitwise_not(roi)
        sigma = cfg.blur_sigma / scale
        if sigma > 0:
            ksize = 2 * int(np.ceil(2.0 * sigma)) + 1  # +-2 sigma is plenty for 8-bit data
            smooth = cv2.GaussianBlur(roi, (ksize, ksize), sigma)
        else:
            smooth = roi
        block = max(3, (cfg.block_size // scale) | 1)
        background = cv2.blur(smooth, (block, block), borderType=cv2.BORDER_REPLICATE)
        height = cv2.subtract(
            smooth, background
        )  # saturates at 0: only bright-above-background remains
        _, binary = cv2.threshold(height, cfg.threshold, 255, cv2.THRESH_BINARY)
        # connectedComponentsWithStats is several times slower than labelling alone here;
        # the statistics come from bincounts over the foreground pixels instead.
        count, labels = cv2.connectedComponents(binary, connectivity=8, ltype=cv2.CV_32S)
        if count <= 1:
            return np.empty((0, 2)), np.empty(0)
        points = cv2.findNonZero(binary).reshape(-1, 2)
        xs = points[:, 0].astype(np.float64)
        ys = points[:, 1].astype(np.float64)
        flat = points[:, 1] * binary.shape[1] + points[:, 0]
        label = labels.ravel()[flat].astype(
            np.intp
        )  # bincount's index type: cast once, not per call
        weight = height.ravel()[flat].astype(np.float64)

        def per_blob(values=None):
            return np.bincount(label, values, minlength=count)[1:]

        working_area = per_blob()
        area = working_area * scale * scale  # in full-resolution pixels, as min_area/max_area are
        total = np.maximum(per_blob(weight), 1e-12)
        wx, wy = weight * xs, weight * ys
        cx, cy = per_blob(wx) / total, per_blob(wy) / total
        # Intensity-weighted second moments about the centroid, plus the 1/12 px^2 of a pixel's
        # extent.
        sxx = per_blob(wx * xs) / total - cx * cx + 1.0 / 12.0
        syy = per_blob(wy * ys) / total - cy * cy + 1.0 / 12.0
        sxy = per_blob(wx * ys) / total - cx * cy
        half_trace, det = (sxx + syy) / 2.0, np.maximum(sxx * syy - sxy * sxy, 1e-12)
        root = np.sqrt(np.maximum(half_trace**2 - det, 0.0))
        major, minor = half_trace + root, np.maximum(half_trace - root, 1e-12)
        elongation = np.sqrt(major / minor)
        # A uniformly filled ellipse has area = 4 pi sqrt(det); a marker, brighter at its centre,
        # scores above 1, while arcs and ragged glare have far less area than their spread.
        # Area and moments both in working pixels, so the ratio does not depend on downscale.
        compactness = working_area / (4.0 * np.pi * np.sqrt(det))
        keep = (
            (area >= cfg.min_area)
            & (area <= cfg.max_area)
            & (compactness >= cfg.min_fill)
            & (elongation <= cfg.max_aspect)
        )
        # A working pixel i covers full-resolution pixels scale*i ... scale*i + scale - 1.
        cx, cy = (cx + 0.5) * scale - 0.5, (cy + 0.5) * scale - 0.5
        inside = self._in_mask(cx, cy, roi_shape)
        if inside is not None:  # whole blobs by their centre: an arc the circle crosses stays one
            keep &= inside
        if not keep.any():
            return np.empty((0, 2)), np.empty(0)
        return np.column_stack([cx[keep] + x0, cy[keep] + y0]), area[keep].astype(np.float64)


def detector_config_yaml(config: DetectorConfig, comment: str = '') -> str:
    """The YAML text of ``config`` (one key per field; crop and mask_center as lists or null)."""
    values = asdict(config.validated())
    for key in ('crop', 'mask_center'):
        if values[key] is not None:
            values[key] = [v if isinstance(v, int) else round(float(v), 2) for v in values[key]]
    header = ''.join(f'# {line}\n' for line in comment.splitlines())
    return header + yaml.safe_dump(values, sort_keys=False, default_flow_style=None)


def save_detector_config(config: DetectorConfig, path, comment: str = '') -> None:
    """Write ``config`` as YAML to ``path`` atomically (temp file, fsync, rename)."""
    write_atomically(path, detector_config_yaml(config, comment))


def load_detector_config(path) -> DetectorConfig:
    """Read a detector configuration YAML; ValueError naming the file and what is wrong."""
    path = os.fspath(path)
    try:
        with open(path) as handle:
            values = yaml.safe_load(handle)
    except OSError as error:
        raise ValueError(f'cannot read detector configuration {path}: {error.strerror}') from error
    except yaml.YAMLError as error:
        raise ValueError(f'detector configuration {path} is not valid YAML: {error}') from error
    if not isinstance(values, dict):
        raise ValueError(f'detector configuration {path} must be a mapping of parameter: value')
    known = {f.name: f for f in fields(DetectorConfig)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f'detector configuration {path}: unknown key(s) {", ".join(unknown)}')
    defaults = DetectorConfig()
    typed = {}
    for key, value in values.items():
        default = getattr(defaults, key)
        if key in ('crop', 'mask_center'):
            if value is not None:
                if not isinstance(value, list | tuple):
                    raise ValueError(f'detector configuration {path}: {key} must be a list')
                cast = int if key == 'crop' else float
                value = tuple(cast(v) for v in value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f'detector configuration {path}: {key} must be true or false')
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f'detector configuration {path}: {key} must be a number')
        elif isinstance(default, int):
            if value != int(value):
                raise ValueError(f'detector configuration {path}: {key} must be an integer')
            value = int(value)
        else:
            value = float(value)
        typed[key] = value
    try:
        return DetectorConfig(**typed).validated()
    except ValueError as error:
        raise ValueError(f'detector configuration {path}: {error}') from error
