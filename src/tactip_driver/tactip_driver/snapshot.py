"""snapshot: save frames of the live camera topic as image files, for ``detect --suggest`` and
as the no-contact reference of ``images_to_dataset``.

    ros2 run tactip_driver snapshot --out init.png [--topic /tactip/image_raw] \\
        [--count 3 --every 0.5] [--timeout 10]

With ``--count N`` (> 1) the frames go to ``init_0.png``, ``init_1.png``, ... taken at least
``--every`` seconds apart (several reference frames must agree, so they show the sensor at
rest). Colour frames are written in the file's usual channel order; 16-bit frames as 16-bit
PNG. Each file is written atomically. Exit code 1 when no frame came within ``--timeout``,
2 for a bad argument or a frame that cannot be converted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import Image
from tactile_common.atomic_file import write_atomically
from tactile_common.image_conversion import ImageConversionError, image_to_numpy
from tactile_common.qos import SENSOR_QOS

from tactile_common import topics

#: File types OpenCV writes.
SUFFIXES = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.pgm', '.ppm')
#: Encodings whose channels OpenCV must reorder before writing (it writes BGR).
RGB_ORDER = {'rgb8': cv2.COLOR_RGB2BGR, 'rgba8': cv2.COLOR_RGBA2BGRA}


def snapshot_paths(out: str, count: int) -> list[Path]:
    """Where ``count`` frames go: ``out`` itself for one, ``stem_i.suffix`` for several."""
    path = Path(out)
    if count == 1:
        return [path]
    return [path.with_name(f'{path.stem}_{index}{path.suffix}') for index in range(count)]


def encode_frame(msg, suffix: str) -> bytes:
    """The frame of an Image message as the bytes of an image file of type ``suffix``."""
    pixels = image_to_numpy(msg)
    if msg.encoding in RGB_ORDER:
        pixels = cv2.cvtColor(pixels, RGB_ORDER[msg.encoding])
    ok, encoded = cv2.imencode(suffix, pixels)
    if not ok:
        raise ImageConversionError(f'OpenCV cannot write {msg.encoding} frames as {suffix}')
    return encoded.tobytes()


def main(argv=None) -> int:
    argv = remove_ros_args(sys.argv if argv is None else ['snapshot', *argv])[1:]
    parser = argparse.ArgumentParser(
        prog='snapshot', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument('--out', required=True, help='image file (.png, .jpg, .bmp, .tif)')
    parser.add_argument('--topic', default=topics.IMAGE_RAW, help='image topic to read')
    parser.add_argument('--count', type=int, default=1, help='frames to save (default 1)')
    parser.add_argument('--every', type=float, default=0.5, help='s between saved frames')
    parser.add_argument('--timeout', type=float, default=10.0, help='s to wait for frames')
    args = parser.parse_args(argv)
    if args.count < 1 or args.every < 0 or args.timeout <= 0:
        parser.error('--count must be >= 1, --every >= 0 and --timeout > 0')
    paths = snapshot_paths(args.out, args.count)
    if not paths[0].parent.is_dir():
        parser.error(f'folder {paths[0].parent} does not exist')
    suffix = paths[0].suffix.lower()
    if suffix not in SUFFIXES:
        parser.error(f'--out must end in one of {", ".join(SUFFIXES)}')
    frames: list = []
    last_taken = [-np.inf]

    def on_image(msg):
        now = time.monotonic()
        if len(frames) < args.count and now - last_taken[0] >= args.every:
            frames.append(msg)
            last_taken[0] = now

    rclpy.init()
    node = rclpy.create_node('snapshot')
    node.create_subscription(Image, args.topic, on_image, SENSOR_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + args.timeout + args.every * (args.count - 1)
    try:
        while len(frames) < args.count and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    if len(frames) < args.count:
        print(
            f'snapshot: {len(frames)} of {args.count} frames from {args.topic} within '
            f'{args.timeout:g} s (is the camera running? ros2 topic hz {args.topic})',
            file=sys.stderr,
        )
        return 1
    try:
        encoded = [encode_frame(msg, suffix) for msg in frames]
    except ImageConversionError as error:
        print(f'snapshot: {error}', file=sys.stderr)
        return 2
    for path, data, msg in zip(paths, encoded, frames, strict=True):
        write_atomically(path, data)
        print(f'wrote {path} ({msg.width}x{msg.height} {msg.encoding})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
