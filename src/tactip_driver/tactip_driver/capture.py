"""The capture loop: read a source in a thread, pace files, drop settling frames, recover from
failures.

ROS-free. ``Capture`` hands each frame, converted to the output encoding and
size, to ``on_frame`` and keeps the counts a status topic reports. A live
camera that fails is closed and reopened with exponential backoff until it
comes back; a file that ends stops or starts again.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
from tactile_common.image_conversion import to_mono8

from .sources import BadFrame, Frame, Passthrough, ReadError, SourceError

OUTPUT_ENCODINGS = ('mono8', 'bgr8')
AT_END = ('stop', 'loop')
_TO_BGR = {
    'bgr8': None,
    '8UC3': None,
    'rgb8': cv2.COLOR_RGB2BGR,
    'bgra8': cv2.COLOR_BGRA2BGR,
    'rgba8': cv2.COLOR_RGBA2BGR,
}
_TO_GRAY = {
    'bgr8': cv2.COLOR_BGR2GRAY,
    '8UC3': cv2.COLOR_BGR2GRAY,
    'rgb8': cv2.COLOR_RGB2GRAY,
    'bgra8': cv2.COLOR_BGRA2GRAY,
    'rgba8': cv2.COLOR_RGBA2GRAY,
}
_MONO = ('mono8', 'mono16', '8UC1', '16UC1')


def to_output(
    pixels: np.ndarray, encoding: str, out_encoding: str, width: int = 0, height: int = 0
) -> np.ndarray:
    """Pixels of any source encoding as ``out_encoding`` (mono8 or bgr8), resized when a size is
    set."""
    if encoding in _MONO:
        image = to_mono8(pixels, encoding)
        if out_encoding == 'bgr8':
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    elif encoding in _TO_GRAY and pixels.ndim == 3:
        if out_encoding == 'mono8':
            image = cv2.cvtColor(pixels, _TO_GRAY[encoding])
        else:
            code = _TO_BGR[encoding]
            image = pixels if code is None else cv2.cvtColor(pixels, code)
    else:
        raise BadFrame(f'cannot convert {encoding} {pixels.shape} pixels to {out_encoding}')
    if width > 0 and height > 0 and image.shape[:2] != (height, width):
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image)


@dataclass
class CaptureSettings:
    encoding: str = 'mono8'  # output encoding: mono8 or bgr8
    width: int = 0  # output size; 0 keeps the source's
    height: int = 0
    drop_frames: int = 0  # frames discarded after a live source (re)opens, while exposure settles
    at_end: str = 'stop'  # a file that ends: 'stop' or 'loop'
    rate: float = 1.0  # replay speed of files relative to their recorded rate
    retry_initial_s: float = 0.5  # first wait before reopening a failed live source
    retry_max_s: float = 5.0  # the wait doubles up to this
    fps_window_s: float = 2.0  # frames/s is measured over this window
    max_lag_s: float = 1.0  # a file this far behind its schedule is re-anchored rather than rushed
    stall_after_s: float = 1.0  # a live camera with no frame for this long is reported 'stalled'

    def validate(self) -> None:
        if self.encoding not in OUTPUT_ENCODINGS:
            raise ValueError(
                f'encoding must be one of {", ".join(OUTPUT_ENCODINGS)}, got {self.encoding!r}'
            )
        if self.at_end not in AT_END:
            raise ValueError(f'at_end must be one of {", ".join(AT_END)}, got {self.at_end!r}')
        if self.width < 0 or self.height < 0 or (self.width == 0) != (self.height == 0):
            raise ValueError(
                f'width and height must both be positive (resize) or both 0 (keep the '
                f'source size), got {self.width}x{self.height}'
            )
        if self.drop_frames < 0:
            raise ValueError(f'drop_frames must be >= 0, got {self.drop_frames}')
        if not self.rate > 0:
            raise ValueError(f'rate must be > 0, got {self.rate}')
        if not 0 < self.retry_initial_s <= self.retry_max_s:
            raise ValueError(
                f'need 0 < retry_initial_s <= retry_max_s, got {self.retry_initial_s}, '
                f'{self.retry_max_s}'
            )
        if not self.stall_after_s > 0:
            raise ValueError(f'stall_after_s must be > 0, got {self.stall_after_s}')


class Capture:
    """Run ``source`` (already open) in a thread; ``on_frame(image, frame)`` gets each output
    image.

    ``on_passthrough(message)`` gets a recording's other topics at their
    times; ``on_event(kind, text)`` hears 'error', 'recovered', 'bad_frame',
    'publish_error', 'end' and 'loop', for logging. A file's frames are
    stamped with ``clock`` when they are released on schedule (a camera
    stamps its own at capture).
    """

    def __init__(
        self,
        source,
        settings: CaptureSettings,
        on_frame,
        on_passthrough=None,
        on_event=None,
        monotonic=time.monotonic,
        clock=time.time_ns,
    ):
        settings.validate()
        self.source = source
        self.settings = settings
        self._on_frame = on_frame
        self._on_passthrough = on_passthrough or (lambda message: None)
        self._on_event = on_event or (lambda kind, text: None)
        self._monotonic = monotonic
        self._clock = clock
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        self._published = deque()
        self._anchor = None
        self._to_drop = settings.drop_frames if source.live else 0
        self._last_capture_ns = None
        self._last_read = None  # monotonic time of the last frame read from the source
        self.state = 'running'
        self.last_error = ''
        self.counts = {
            'frames': 0,
            'dropped': 0,
            'discarded_at_start': 0,
            'bad_frames': 0,
            'read_failures': 0,
            'reconnects': 0,
            'loops': 0,
            'passthrough': 0,
            'late': 0,
            'publish_errors': 0,
            'source_errors': 0,
        }

    def start(self) -> None:
        self._last_read = self._monotonic()
        self._thread = threading.Thread(target=self._run, name='tactip-capture', daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 15.0) -> None:
        """Stop the thread and close the source (a camera read in progress may take its
        timeout)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.source.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def fps(self) -> float:
        """Frames handed on per second over the last ``fps_window_s``."""
        now = self._monotonic()
        with self._lock:
            while self._published and self._published[0] < now - self.settings.fps_window_s:
                self._published.popleft()
            times = list(self._published)
        if len(times) < 2:
            return 0.0
        return (len(times) - 1) / max(times[-1] - times[0], 1e-9)

    def status(self) -> dict:
        """Counts, state and last error; a live camera silent for ``stall_after_s`` reads as
        'stalled'.

        A stalled V4L2 read blocks until OpenCV's own timeout (about 10 s), so
        the stall is seen here, from outside the blocked thread, long before
        the read fails and reconnecting starts.
        """
        with self._lock:
            values = dict(self.counts)
            values.update(state=self.state, last_error=self.last_error)
            last_read = self._last_read
        if self.source.live and values['state'] == 'running' and last_read is not None:
            silent = self._monotonic() - last_read
            if silent > self.settings.stall_after_s:
                values.update(
                    state='stalled', last_error=f'no frame from the camera for {silent:.1f} s'
                )
        values['fps'] = round(self.fps(), 2)
        values['source'] = self.source.description
        return values

    def _set(self, **fields) -> None:
        with self._lock:
            for key, value in fields.items():
                setattr(self, key, value)

    def _count(self, key: str, by: int = 1) -> None:
        with self._lock:
            self.counts[key] += by

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                item = self.source.read()
            except BadFrame as error:
                self._count('bad_frames')
                self._set(last_error=str(error))
                self._on_event('bad_frame', str(error))
                continue
            except (ReadError, cv2.error, OSError) as error:
                self._recover(str(error))
                continue
            except (
                Exception
            ) as error:  # the rest of the source cannot be read (e.g. a corrupt recording)
                self._count('source_errors')
                self._set(
                    state='error',
                    last_error=f'{self.source.description}: cannot read on: {error!r}',
                )
                self._on_event('error', self.last_error)
                return
            with self._lock:
                self._last_read = self._monotonic()
            if item is None:
                if not self._end_of_file():
                    return
                continue
            if not self._pace(item.media_ns):
                return
            if isinstance(item, Frame) and not self.source.live:
                item.capture_ns = self._clock()
            try:
                if isinstance(item, Passthrough):
                    self._count('passthrough')
                    self._on_passthrough(item)
                else:
                    self._handle(item)
            except Exception as error:  # a failing consumer must not end the capture thread
                self._count('publish_errors')
                self._set(last_error=f'handing on a frame failed: {error!r}')
                self._on_event('publish_error', self.last_error)

    def _handle(self, frame: Frame) -> None:
        if self._to_drop > 0:
            self._to_drop -= 1
            self._count('discarded_at_start')
            self._last_capture_ns = frame.capture_ns
            return
        self._count_missed(frame.capture_ns)
        settings = self.settings
        try:
            image = to_output(
                frame.pixels, frame.encoding, settings.encoding, settings.width, settings.height
            )
        except BadFrame as error:
            self._count('bad_frames')
            self._set(last_error=str(error))
            self._on_event('bad_frame', str(error))
            return
        self._on_frame(image, frame)
        with self._lock:
            self.counts['frames'] += 1
            self._published.append(self._monotonic())

    def _count_missed(self, capture_ns: int) -> None:
        """Estimate frames a live camera produced that never reached us, from gaps in capture
        times."""
        last, self._last_capture_ns = self._last_capture_ns, capture_ns
        fps = getattr(self.source, 'nominal_fps', 0.0)
        if not self.source.live or last is None or not fps:
            return
        periods = (capture_ns - last) * fps / 1e9
        if periods > 1.5:
            self._count('dropped', int(round(periods)) - 1)

    def _pace(self, media_ns) -> bool:
        """Wait until a file item is due at ``rate``; False when stopped meanwhile."""
        if media_ns is None:
            return True
        now = self._monotonic()
        if self._anchor is None:
            self._anchor = (now, media_ns)
            return True
        due = self._anchor[0] + (media_ns - self._anchor[1]) / 1e9 / self.settings.rate
        if due < now - self.settings.max_lag_s or media_ns < self._anchor[1]:
            self._count('late')
            self._anchor = (now, media_ns)
            return True
        if due > now:
            return not self._stop.wait(due - now)
        return True

    def _end_of_file(self) -> bool:
        """At the end of a file: reopen it (loop) and return True, or finish and return False."""
        if self.settings.at_end != 'loop':
            self._set(state='finished')
            self._on_event('end', f'{self.source.description}: end of file')
            return False
        self.source.close()
        try:
            self.source.open()
        except SourceError as error:
            self._recover(str(error), already_closed=True)
            return True
        self._count('loops')
        self._anchor = None
        self._on_event('loop', f'{self.source.description}: starting again')
        return True

    def _recover(self, reason: str, already_closed: bool = False) -> None:
        """Report a failure, then reopen the source with exponential backoff until it works or we
        stop."""
        self._count('read_failures')
        self._set(state='reconnecting', last_error=reason)
        self._on_event('error', reason)
        if not already_closed:
            self.source.close()
        delay = self.settings.retry_initial_s
        while not self._stop.wait(delay):
            try:
                self.source.open()
            except SourceError as error:
                self._set(last_error=f'{reason}; reopening failed: {error}')
                delay = min(delay * 2, self.settings.retry_max_s)
                continue
            self._count('reconnects')
            self._set(state='running', _last_read=self._monotonic())
            self._anchor = None
            self._last_capture_ns = None
            self._to_drop = self.settings.drop_frames if self.source.live else 0
            self._on_event('recovered', f'{self.source.description} is back after: {reason}')
            return
