"""The ROS-free capture core: real decode paths (OpenCV video, PNG folder), pacing, failure and
recovery."""

import threading
import time

import cv2
import numpy as np
import pytest
from driver_helpers import frame_index, synthetic_frame
from tactip_driver.capture import Capture, CaptureSettings, to_output
from tactip_driver.sources import (
    BadFrame,
    Frame,
    ImageFolderSource,
    ReadError,
    SourceError,
    VideoFileSource,
    open_source,
)


class Collector:
    """on_frame / on_event sink that remembers what it got."""

    def __init__(self):
        self.images, self.frames, self.events = [], [], []
        self.done = threading.Event()

    def on_frame(self, image, frame):
        self.images.append(image)
        self.frames.append(frame)

    def on_event(self, kind, text):
        self.events.append((kind, text))
        if kind == 'end':
            self.done.set()


def run_to_end(source, **settings):
    sink = Collector()
    capture = Capture(source, CaptureSettings(**settings), sink.on_frame, on_event=sink.on_event)
    started = time.monotonic()
    capture.start()
    assert sink.done.wait(30), f'no end of file; events: {sink.events}'
    elapsed = time.monotonic() - started
    capture.stop()
    return sink, capture, elapsed


def test_video_file_frames_arrive_in_order_at_the_file_rate(video_file):
    source = open_source(str(video_file))
    assert isinstance(source, VideoFileSource) and source.nominal_fps == pytest.approx(20.0)
    sink, capture, elapsed = run_to_end(source, encoding='mono8')
    assert [frame_index(image) for image in sink.images] == list(range(30))
    assert all(image.shape == (480, 640) and image.dtype == np.uint8 for image in sink.images)
    # Paced at 20 frames/s: 29 intervals cannot take less than 1.45 s (sleeping only ever delays).
    assert elapsed >= 29 / 20.0 * 0.98
    media = [frame.media_ns for frame in sink.frames]
    assert media == [round(i * 1e9 / 20.0) for i in range(30)]
    status = capture.status()
    assert (
        status['state'] == 'finished' and status['frames'] == 30 and status['read_failures'] == 0
    )


def test_replay_rate_speeds_a_video_up(video_file):
    sink, _, elapsed = run_to_end(open_source(str(video_file)), rate=4.0)
    assert len(sink.images) == 30 and elapsed >= 29 / 80.0 * 0.98


def test_bgr8_output_and_resize(video_file):
    sink, _, _ = run_to_end(
        open_source(str(video_file)), encoding='bgr8', width=320, height=240, rate=10.0
    )
    assert sink.images[0].shape == (240, 320, 3)
    assert [frame_index(image) for image in sink.images] == list(range(30))


def test_image_folder_in_name_order_with_colour_and_a_corrupt_file(image_folder):
    (image_folder / 'frame_005.png').write_bytes(b'not a png')
    (image_folder / 'notes.txt').write_text('ignored: not an image extension')
    source = open_source(str(image_folder), fps=200.0)
    assert isinstance(source, ImageFolderSource)
    sink, capture, _ = run_to_end(source)
    assert [frame_index(image) for image in sink.images] == [0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11]
    assert all(image.ndim == 2 for image in sink.images)  # the colour PNG became mono8 too
    status = capture.status()
    assert status['bad_frames'] == 1 and 'frame_005.png' in status['last_error']
    assert ('bad_frame', status['last_error']) in sink.events


def test_loop_starts_the_file_again(image_folder):
    sink = Collector()
    capture = Capture(
        open_source(str(image_folder), fps=500.0),
        CaptureSettings(at_end='loop'),
        sink.on_frame,
        on_event=sink.on_event,
    )
    capture.start()
    try:
        deadline = time.monotonic() + 20
        while len(sink.images) < 30 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        capture.stop()
    indices = [frame_index(image) for image in sink.images[:30]]
    assert indices == list(range(12)) + list(range(12)) + list(range(6))
    assert capture.status()['loops'] >= 2 and capture.status()['state'] == 'running'


class FlakyCamera:
    """A live source that fails like an unplugged camera: reads fail, then reopening fails a few
    times."""

    live = True
    description = 'flaky test camera'

    def __init__(self, fail_after=8, failed_opens=2, fps=100.0):
        self.nominal_fps = fps
        self.fail_after = fail_after
        self.failed_opens = failed_opens
        self.opened = 1
        self.open_attempts = 0
        self.count = 0
        self.plugged = True
        self.lock = threading.Lock()

    def open(self):
        self.open_attempts += 1
        if self.failed_opens > 0:
            self.failed_opens -= 1
            raise SourceError('cannot open camera /dev/video9: the device does not exist')
        self.opened += 1
        self.plugged = True

    def read(self):
        time.sleep(1.0 / self.nominal_fps)
        if self.opened == 1 and self.count == self.fail_after:
            self.plugged = False
        if not self.plugged:
            raise ReadError('flaky test camera: no frame (unplugged or stalled)')
        self.count += 1
        return Frame(synthetic_frame(self.count % 30), 'mono8', time.time_ns())

    def close(self):
        pass


def test_a_failing_camera_is_reported_retried_with_backoff_and_resumes():
    camera = FlakyCamera()
    sink = Collector()
    capture = Capture(
        camera,
        CaptureSettings(drop_frames=3, retry_initial_s=0.01, retry_max_s=0.04),
        sink.on_frame,
        on_event=sink.on_event,
    )
    capture.start()
    try:
        deadline = time.monotonic() + 20
        while (
            capture.status()['reconnects'] < 1 or len(sink.images) < 10
        ) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        capture.stop()
    status = capture.status()
    kinds = [kind for kind, _ in sink.events]
    assert kinds[0] == 'error' and 'recovered' in kinds
    assert status['read_failures'] == 1 and status['reconnects'] == 1 and camera.open_attempts == 3
    assert status['state'] == 'running' and 'unplugged' in status['last_error']
    # Three frames dropped at start and three after the reconnect: frames 1-3 and 9-11 never
    # arrive.
    assert status['discarded_at_start'] == 6
    indices = [frame_index(image) for image in sink.images]
    assert indices[:5] == [4, 5, 6, 7, 8] and indices[5:8] == [12, 13, 14]


class SlowStart(FlakyCamera):
    def __init__(self):
        super().__init__(fail_after=10**9, failed_opens=0)


def test_gaps_in_capture_times_count_as_dropped_frames():
    camera = SlowStart()
    frames = iter([0, 10, 20, 50, 60, 100])  # ms at 100 frames/s: 2 missing after 20, 3 after 60

    def read():
        try:
            stamp = next(frames)
        except StopIteration:
            raise ReadError('done') from None
        return Frame(synthetic_frame(1), 'mono8', stamp * 1_000_000)

    camera.read = read
    sink = Collector()
    capture = Capture(
        camera,
        CaptureSettings(retry_initial_s=60, retry_max_s=60),
        sink.on_frame,
        on_event=sink.on_event,
    )
    capture.start()
    deadline = time.monotonic() + 10
    while not sink.events and time.monotonic() < deadline:
        time.sleep(0.01)
    capture.stop(timeout=1)
    assert capture.status()['frames'] == 6 and capture.status()['dropped'] == 5


class StallingCamera(FlakyCamera):
    """A live source whose read blocks, as a stalled V4L2 camera's does, until ``resume`` is
    set."""

    def __init__(self, stall_after=5):
        super().__init__(fail_after=10**9, failed_opens=0)
        self.stall_after = stall_after
        self.stalled = threading.Event()
        self.resume = threading.Event()

    def read(self):
        if self.count == self.stall_after and not self.resume.is_set():
            self.stalled.set()
            self.resume.wait(30)
        return super().read()


def wait_until(predicate, timeout=10):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def test_a_camera_stalled_inside_its_read_is_reported_before_the_read_times_out():
    camera = StallingCamera()
    sink = Collector()
    capture = Capture(
        camera, CaptureSettings(stall_after_s=0.2), sink.on_frame, on_event=sink.on_event
    )
    capture.start()
    try:
        assert camera.stalled.wait(10)
        assert capture.status()['state'] == 'running'  # silent for less than stall_after_s so far
        assert wait_until(lambda: capture.status()['state'] == 'stalled', timeout=5)
        assert capture.status()['last_error'].startswith('no frame from the camera for ')
        camera.resume.set()
        assert wait_until(lambda: capture.status()['state'] == 'running' and len(sink.images) > 5)
    finally:
        camera.resume.set()
        capture.stop()
    assert capture.status()['read_failures'] == 0  # a stall that ends is not a failure


def test_a_file_that_pauses_is_not_a_stalled_camera(image_folder):
    sink = Collector()
    capture = Capture(
        open_source(str(image_folder), fps=2.0),
        CaptureSettings(stall_after_s=0.05),
        sink.on_frame,
        on_event=sink.on_event,
    )
    capture.start()
    try:
        assert wait_until(lambda: len(sink.images) >= 2)
        assert capture.status()['state'] == 'running'  # 0.5 s between frames, stall_after_s 0.05
    finally:
        capture.stop()


@pytest.mark.parametrize(
    'spec,needle',
    [
        ('/no/such/video.avi', 'no file or folder of that name'),
        ('/dev/video97', 'the device does not exist'),
        ('', 'no source given'),
    ],
)
def test_unopenable_sources_say_what_was_tried(spec, needle):
    with pytest.raises(SourceError, match=needle):
        open_source(spec)


def test_a_camera_index_that_does_not_open_lists_the_backends_tried():
    with pytest.raises(SourceError) as error:
        open_source('7')
    assert 'V4L2: not opened' in str(error.value) and 'video devices present' in str(error.value)


def test_empty_folder_and_non_video_file(tmp_path):
    with pytest.raises(SourceError, match='no .png'):
        open_source(str(tmp_path))
    text = tmp_path / 'notes.txt'
    text.write_text('not a video')
    with pytest.raises(SourceError, match='not a video it can decode'):
        open_source(str(text))


def test_to_output_conversions():
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 200  # red in RGB order
    assert to_output(rgb, 'rgb8', 'bgr8')[0, 0].tolist() == [0, 0, 200]
    assert to_output(rgb, 'rgb8', 'mono8')[0, 0] == round(0.299 * 200)
    assert to_output(np.full((1, 2), 0xAB00, np.uint16), 'mono16', 'mono8').tolist() == [
        [0xAB, 0xAB]
    ]
    assert to_output(np.zeros((4, 6), np.uint8), 'mono8', 'bgr8', 3, 2).shape == (2, 3, 3)
    with pytest.raises(BadFrame, match='cannot convert'):
        to_output(np.zeros((2, 2), np.uint8), 'yuv422', 'mono8')


@pytest.mark.parametrize(
    'settings,needle',
    [
        (dict(encoding='rgb8'), 'encoding'),
        (dict(at_end='rewind'), 'at_end'),
        (dict(width=640), 'width'),
        (dict(drop_frames=-1), 'drop_frames'),
        (dict(rate=0.0), 'rate'),
        (dict(retry_initial_s=0.0), 'retry'),
        (dict(stall_after_s=0.0), 'stall_after_s'),
    ],
)
def test_invalid_settings_are_refused(settings, needle):
    with pytest.raises(ValueError, match=needle):
        CaptureSettings(**settings).validate()


def test_mjpg_decode_really_happened(video_file):
    """The .avi holds JPEG frames, not raw pixels: decoded frames differ slightly from the
    originals."""
    capture = cv2.VideoCapture(str(video_file))
    ok, first = capture.read()
    capture.release()
    assert ok and int(
        cv2.VideoCapture(str(video_file)).get(cv2.CAP_PROP_FOURCC)
    ) == cv2.VideoWriter_fourcc(*'MJPG')
    assert not np.array_equal(first[..., 0], synthetic_frame(0))


def test_simulated_tactip_frames_survive_the_video_round_trip(sim_video):
    path, originals = sim_video
    sink, capture, _ = run_to_end(open_source(str(path)), rate=5.0)
    assert len(sink.images) == len(originals) and capture.status()['bad_frames'] == 0
    errors = np.array(
        [
            [np.abs(image.astype(np.int16) - original).mean() for original in originals]
            for image in sink.images
        ]
    )
    assert np.all(np.diag(errors) < 3.0)  # JPEG loss only
    assert list(errors.argmin(axis=1)) == list(
        range(len(originals))
    )  # each frame is its own original


class FakeVideoCapture:
    """Stands in for cv2.VideoCapture of a V4L2 camera: remembers settings, can be unplugged."""

    instances = []
    openable = True
    plugged = True

    def __init__(self, device, backend):
        self.device, self.backend = device, backend
        self.settings = []
        self.values = {
            cv2.CAP_PROP_FRAME_WIDTH: 1280.0,
            cv2.CAP_PROP_FRAME_HEIGHT: 720.0,
            cv2.CAP_PROP_FPS: 30.0,
        }
        FakeVideoCapture.instances.append(self)

    def isOpened(self):
        return self.openable and self.backend == cv2.CAP_V4L2

    def set(self, prop, value):
        self.settings.append((prop, value))
        self.values[prop] = value
        return True

    def get(self, prop):
        return self.values.get(prop, -1.0)

    def grab(self):
        return FakeVideoCapture.plugged

    def retrieve(self):
        return True, np.full(
            (
                int(self.values[cv2.CAP_PROP_FRAME_HEIGHT]),
                int(self.values[cv2.CAP_PROP_FRAME_WIDTH]),
                3,
            ),
            90,
            np.uint8,
        )

    def release(self):
        pass


@pytest.fixture
def fake_v4l2(monkeypatch):
    import tactip_driver.sources as sources

    FakeVideoCapture.instances, FakeVideoCapture.openable, FakeVideoCapture.plugged = (
        [],
        True,
        True,
    )
    monkeypatch.setattr(sources.cv2, 'VideoCapture', FakeVideoCapture)
    return FakeVideoCapture


def test_camera_settings_reach_the_driver_in_order(fake_v4l2):
    source = open_source('2', width=640, height=480, fps=60.0, exposure=156.0, brightness=-12.0)
    capture = fake_v4l2.instances[-1]
    assert capture.device == 2 and capture.backend == cv2.CAP_V4L2
    props = [prop for prop, _ in capture.settings]
    assert props == [
        cv2.CAP_PROP_FRAME_WIDTH,
        cv2.CAP_PROP_FRAME_HEIGHT,
        cv2.CAP_PROP_FPS,
        cv2.CAP_PROP_AUTO_EXPOSURE,
        cv2.CAP_PROP_EXPOSURE,
        cv2.CAP_PROP_BRIGHTNESS,
    ]
    assert (
        dict(capture.settings)[cv2.CAP_PROP_AUTO_EXPOSURE] == 1
    )  # manual, before the exposure value
    assert dict(capture.settings)[cv2.CAP_PROP_EXPOSURE] == 156.0
    assert cv2.CAP_PROP_CONTRAST not in props  # NaN: left as the camera has it
    assert (
        source.actual['width'] == 640
        and source.actual['fps'] == 60.0
        and source.nominal_fps == 60.0
    )
    frame = source.read()
    assert (
        frame.encoding == 'bgr8' and frame.pixels.shape == (480, 640, 3) and frame.media_ns is None
    )


def test_camera_left_at_its_defaults_and_unplugged(fake_v4l2):
    source = open_source(
        '/dev/null', width=0, height=0
    )  # /dev/null exists, so the fake "opens" it
    assert fake_v4l2.instances[-1].settings == [
        (cv2.CAP_PROP_FPS, 30.0)
    ]  # size, exposure... untouched
    assert source.actual['width'] == 1280
    fake_v4l2.plugged = False
    with pytest.raises(ReadError, match='unplugged'):
        source.read()
    source.close()
    fake_v4l2.openable = False
    with pytest.raises(SourceError, match='V4L2: not opened.*any OpenCV backend: not opened'):
        source.open()


def test_a_consumer_that_raises_does_not_stop_the_capture(image_folder):
    sink = Collector()

    def on_frame(image, frame):
        if frame_index(image) == 2:
            raise RuntimeError('publisher gone')
        sink.on_frame(image, frame)

    capture = Capture(
        open_source(str(image_folder), fps=500.0),
        CaptureSettings(),
        on_frame,
        on_event=sink.on_event,
    )
    capture.start()
    assert sink.done.wait(20)
    capture.stop()
    assert [frame_index(image) for image in sink.images] == [0, 1] + list(range(3, 12))
    assert (
        capture.status()['publish_errors'] == 1
        and 'publisher gone' in capture.status()['last_error']
    )
