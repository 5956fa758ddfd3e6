"""A recording damaged on disk ends its replay with a reported error, never a silent stop."""

import numpy as np
from driver_helpers import synthetic_frame
from rclpy.serialization import serialize_message
from tactile_common.image_conversion import numpy_to_image
from tactip_driver.capture import Capture, CaptureSettings
from tactip_driver.mcap_io import McapRecorder
from tactip_driver.sources import McapSource


def write_recording(path, frames=30):
    with McapRecorder(str(path), compression='zstd', chunk_size=200_000) as recorder:
        recorder.add_topic('/tactip/image_raw', 'sensor_msgs/msg/Image')
        for index in range(frames):
            stamp_ns = 1_000_000_000 + index * 10_000_000
            image = numpy_to_image(synthetic_frame(index), 'mono8', frame_id='tactip_camera')
            recorder.write('/tactip/image_raw', serialize_message(image), stamp_ns)


def test_a_corrupt_chunk_ends_the_replay_with_an_error_and_the_thread_says_so(tmp_path):
    path = tmp_path / 'run.mcap'
    write_recording(path)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)  # zero bytes inside a compressed chunk
    path.write_bytes(bytes(data))

    source = McapSource(str(path))
    # the summary at the end is intact: the damage shows only when that chunk is read
    source.open()
    frames, events = [], []
    capture = Capture(
        source,
        CaptureSettings(rate=50.0),
        lambda image, frame: frames.append(image),
        on_event=lambda kind, text: events.append((kind, text)),
    )
    capture.start()
    capture._thread.join(timeout=30)
    status = capture.status()
    capture.stop()
    assert not capture._thread.is_alive()
    assert status['state'] == 'error', status
    assert status['source_errors'] == 1
    assert 'cannot read on' in status['last_error']
    assert any(kind == 'error' for kind, _ in events)
    assert 0 < len(frames) < 30  # the frames before the damage were replayed
    for index, image in enumerate(frames):  # and none of them was damaged silently
        assert np.array_equal(image, synthetic_frame(index))
