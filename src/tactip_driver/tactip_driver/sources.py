"""Where TacTip frames come from: a camera (V4L2), a video file, an image folder, or an MCAP
recording.

ROS-free. Every source has ``open()`` (raises SourceError naming what was
tried), ``read()`` (a Frame, a Passthrough message, or None at the end of a
file; raises ReadError when a live camera fails, BadFrame for one unusable
frame), ``close()``, and the flags ``live`` and ``description``.
"""

from __future__ import annotations

import glob
import os
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from tactile_common.conversions import stamp_to_ns
from tactile_common.image_conversion import ImageConversionError, image_to_numpy

from tactile_common import topics

from .mcap_io import McapIoError, McapRecording, decode

IMAGE_TYPE = 'sensor_msgs/msg/Image'
IMAGE_EXTENSIONS = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.pgm', '.ppm')
BACKEND_NAMES = {cv2.CAP_V4L2: 'V4L2', cv2.CAP_ANY: 'any OpenCV backend'}


#: The image topic as a recording of the default namespace names it.
RECORDED_IMAGE_TOPIC = topics.resolved(topics.IMAGE_RAW)


class SourceError(Exception):
    """A source cannot be opened; the text lists what was tried."""


class ReadError(Exception):
    """A live source stopped delivering frames (unplugged camera, failed read)."""


class BadFrame(Exception):
    """One frame cannot be used (unreadable image file, undecodable message); the next may be
    fine."""


@dataclass
class Frame:
    pixels: np.ndarray  # (H, W) or (H, W, C) as read
    encoding: str  # layout of ``pixels``: mono8, mono16, bgr8, bgra8, rgb8, rgba8
    capture_ns: int  # wall-clock time the frame was captured (or read, for files)
    media_ns: int | None = None  # position in a file, for pacing; None for live sources
    recorded_stamp_ns: int | None = None  # header stamp stored in a recording


@dataclass
class Passthrough:
    """A recorded non-image message, replayed next to the images at its recorded time."""

    topic: str
    type_name: str
    data: bytes
    media_ns: int
    header_stamp_ns: int | None = field(default=None)


def _encoding_of(pixels: np.ndarray) -> str:
    """Encoding of an array as OpenCV reads it (colour is BGR order)."""
    if pixels.ndim == 2:
        return 'mono16' if pixels.dtype == np.uint16 else 'mono8'
    if pixels.dtype != np.uint8:
        raise BadFrame(f'unsupported {pixels.dtype} colour image')
    return {1: 'mono8', 3: 'bgr8', 4: 'bgra8'}[pixels.shape[2]]


def _squeeze(pixels: np.ndarray) -> np.ndarray:
    return pixels[:, :, 0] if pixels.ndim == 3 and pixels.shape[2] == 1 else pixels


class _OpenCvSource:
    """What the sources read through cv2.VideoCapture share: releasing it."""

    _capture = None

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None


class CameraSource(_OpenCvSource):
    """A USB camera by index or /dev/video path, through V4L2 (then any backend OpenCV has)."""

    live = True

    def __init__(
        self,
        device,
        width=0,
        height=0,
        fps=0.0,
        exposure=float('nan'),
        brightness=float('nan'),
        contrast=float('nan'),
        clock=time.time_ns,
        backends=(cv2.CAP_V4L2, cv2.CAP_ANY),
    ):
        self.device = device
        self.description = f'camera {device}'
        self.requested = {
            'width': width,
            'height': height,
            'fps': fps,
            'exposure': exposure,
            'brightness': brightness,
            'contrast': contrast,
        }
        self.actual: dict[str, float] = {}
        self._clock = clock
        self._backends = backends
        self._capture = None

    @property
    def nominal_fps(self) -> float:
        return self.actual.get('fps') or self.requested['fps'] or 0.0

    def open(self) -> None:
        tried = []
        if isinstance(self.device, str) and not os.path.exists(self.device):
            present = sorted(glob.glob('/dev/video*'))
            raise SourceError(
                f'cannot open camera {self.device}: the device does not exist '
                f'(video devices present: {", ".join(present) or "none"})'
            )
        for backend in self._backends:
            capture = cv2.VideoCapture(self.device, backend)
            if capture.isOpened():
                self._capture = capture
                self._apply_settings()
                return
            capture.release()
            tried.append(f'{self.device} via {BACKEND_NAMES.get(backend, backend)}: not opened')
        present = sorted(glob.glob('/dev/video*'))
        raise SourceError(
            f'cannot open camera {self.device}; tried: {"; ".join(tried)} '
            f'(video devices present: {", ".join(present) or "none"}; is another program '
            f'using it, and may this user read it (group video)?)'
        )

    def _apply_settings(self) -> None:
        request = self.requested
        capture = self._capture
        if request['width'] > 0 and request['height'] > 0:
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, request['width'])
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, request['height'])
        if request['fps'] > 0:
            capture.set(cv2.CAP_PROP_FPS, request['fps'])
        if not np.isnan(request['exposure']):
            capture.set(
                cv2.CAP_PROP_AUTO_EXPOSURE, 1
            )  # V4L2 "manual" mode, needed before EXPOSURE takes
            capture.set(cv2.CAP_PROP_EXPOSURE, request['exposure'])
        for name, prop in (
            ('brightness', cv2.CAP_PROP_BRIGHTNESS),
            ('contrast', cv2.CAP_PROP_CONTRAST),
        ):
            if not np.isnan(request[name]):
                capture.set(prop, request[name])
        self.actual = {
            'width': capture.get(cv2.CAP_PROP_FRAME_WIDTH),
            'height': capture.get(cv2.CAP_PROP_FRAME_HEIGHT),
            'fps': capture.get(cv2.CAP_PROP_FPS),
            'exposure': capture.get(cv2.CAP_PROP_EXPOSURE),
            'brightness': capture.get(cv2.CAP_PROP_BRIGHTNESS),
            'contrast': capture.get(cv2.CAP_PROP_CONTRAST),
        }

    def read(self) -> Frame:
        if self._capture is None:
            raise ReadError(f'{self.description} is not open')
        if not self._capture.grab():
            raise ReadError(f'{self.description}: no frame (unplugged or stalled)')
        stamp = self._clock()
        ok, pixels = self._capture.retrieve()
        if not ok or pixels is None:
            raise ReadError(f'{self.description}: frame could not be retrieved')
        pixels = _squeeze(pixels)
        return Frame(pixels, _encoding_of(pixels), stamp)


class VideoFileSource(_OpenCvSource):
    """A video file decoded by OpenCV (FFmpeg), paced at the file's own frame rate."""

    live = False

    def __init__(self, path, fallback_fps=30.0, clock=time.time_ns):
        self.path = os.fspath(path)
        self.description = f'video {self.path}'
        self._fallback_fps = fallback_fps
        self._clock = clock
        self._capture = None
        self._index = 0
        self.nominal_fps = fallback_fps

    def open(self) -> None:
        if not os.path.isfile(self.path):
            raise SourceError(f'cannot open video {self.path}: no such file')
        capture = cv2.VideoCapture(self.path, cv2.CAP_FFMPEG)
        if not capture.isOpened():
            capture.release()
            raise SourceError(
                f'cannot open video {self.path}; tried OpenCV FFmpeg: not a video it can decode'
            )
        fps = capture.get(cv2.CAP_PROP_FPS)
        self.nominal_fps = fps if fps and fps > 0 else self._fallback_fps
        self._capture = capture
        self._index = 0

    def read(self) -> Frame | None:
        ok, pixels = self._capture.read()
        if not ok or pixels is None:
            return None
        media = round(self._index * 1e9 / self.nominal_fps)
        self._index += 1
        pixels = _squeeze(pixels)
        return Frame(pixels, _encoding_of(pixels), self._clock(), media_ns=media)


class ImageFolderSource:
    """Every image file of a folder in name order (zero-pad the numbers), paced at ``fps``."""

    live = False

    def __init__(self, path, fps=30.0, clock=time.time_ns):
        self.path = os.fspath(path)
        self.description = f'image folder {self.path}'
        self.nominal_fps = fps
        self._clock = clock
        self._files: list[str] = []
        self._index = 0

    def open(self) -> None:
        if not os.path.isdir(self.path):
            raise SourceError(f'cannot open image folder {self.path}: not a directory')
        self._files = sorted(
            os.path.join(self.path, name)
            for name in os.listdir(self.path)
            if name.lower().endswith(IMAGE_EXTENSIONS)
        )
        if not self._files:
            raise SourceError(
                f'cannot open image folder {self.path}: no {"/".join(IMAGE_EXTENSIONS)} files in '
                'it'
            )
        self._index = 0

    def read(self) -> Frame | None:
        if self._index >= len(self._files):
            return None
        index = self._index
        self._index += 1
        pixels = cv2.imread(self._files[index], cv2.IMREAD_UNCHANGED)
        if pixels is None:
            raise BadFrame(f'{self._files[index]} is not a readable image')
        pixels = _squeeze(pixels)
        return Frame(
            pixels,
            _encoding_of(pixels),
            self._clock(),
            media_ns=round(index * 1e9 / self.nominal_fps),
        )

    def close(self) -> None:
        self._files = []


class McapSource:
    """Images of one topic of an MCAP recording, plus chosen other topics, at their recorded
    times."""

    live = False

    def __init__(
        self, path, image_topic=RECORDED_IMAGE_TOPIC, passthrough_topics=(), clock=time.time_ns
    ):
        self.path = os.fspath(path)
        self.description = f'recording {self.path} ({image_topic})'
        self.image_topic = image_topic
        self.passthrough_topics = list(passthrough_topics)
        self.nominal_fps = 0.0
        self.topic_types: dict[str, str] = {}
        self.complete = True
        self._clock = clock
        self._messages = None

    def open(self) -> None:
        try:
            recording = McapRecording(self.path)
        except McapIoError as error:
            raise SourceError(f'cannot open recording: {error}') from error
        found = recording.topics
        if found.get(self.image_topic) != IMAGE_TYPE:
            listing = (
                ', '.join(f'{topic} ({kind})' for topic, kind in sorted(found.items())) or 'none'
            )
            raise SourceError(
                f'cannot replay {self.path}: no {IMAGE_TYPE} topic {self.image_topic!r} in it '
                f'(topics in the file: {listing})'
            )
        self.complete = recording.complete
        self.topic_types = {
            topic: found[topic] for topic in self.passthrough_topics if topic in found
        }
        self._messages = recording.messages([self.image_topic, *self.topic_types])

    @property
    def missing_topics(self) -> list[str]:
        return [topic for topic in self.passthrough_topics if topic not in self.topic_types]

    def read(self) -> Frame | Passthrough | None:
        message = next(self._messages, None)
        if message is None:
            return None
        try:
            decoded = decode(message)
        except Exception as error:  # the decoder raises assorted errors on corrupt CDR
            raise BadFrame(
                f'{message.topic}: cannot decode a recorded message ({error})'
            ) from error
        header = getattr(decoded, 'header', None)
        stamp = stamp_to_ns(header.stamp) if header is not None else None
        if message.topic != self.image_topic:
            return Passthrough(
                message.topic, message.type_name, message.data, message.log_time_ns, stamp
            )
        try:
            pixels = image_to_numpy(decoded)
        except ImageConversionError as error:
            raise BadFrame(f'recorded image: {error}') from error
        return Frame(
            pixels,
            decoded.encoding,
            self._clock(),
            media_ns=message.log_time_ns,
            recorded_stamp_ns=stamp,
        )

    def close(self) -> None:
        if self._messages is not None:
            self._messages.close()
            self._messages = None


def open_source(
    spec: str,
    *,
    width=0,
    height=0,
    fps=30.0,
    exposure=float('nan'),
    brightness=float('nan'),
    contrast=float('nan'),
    image_topic=RECORDED_IMAGE_TOPIC,
    passthrough_topics=(),
    clock=time.time_ns,
):
    """Make and open the source ``spec`` names: a device index ('0'), /dev/video*, a folder, a
    .mcap or a video.

    Raises SourceError naming the interpretation and what was tried.
    """
    spec = str(spec).strip()
    if not spec:
        raise SourceError(
            'no source given: set a camera index (0), a /dev/video path, a video file, '
            'an image folder or an .mcap recording'
        )
    if spec.isdigit():
        source = CameraSource(int(spec), width, height, fps, exposure, brightness, contrast, clock)
    elif spec.startswith('/dev/'):
        source = CameraSource(spec, width, height, fps, exposure, brightness, contrast, clock)
    elif os.path.isdir(spec):
        source = ImageFolderSource(spec, fps, clock)
    elif spec.lower().endswith(('.mcap', '.mcap.partial')):
        source = McapSource(spec, image_topic, passthrough_topics, clock)
    elif os.path.isfile(spec):
        source = VideoFileSource(spec, fps, clock)
    else:
        raise SourceError(
            f'cannot open {spec!r}: it is not a camera index, not a /dev/ device, and no file or '
            f'folder of that name exists (working directory {os.getcwd()})'
        )
    source.open()
    return source
