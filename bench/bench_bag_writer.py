"""Write rate of airbrake_ros.bag.BagWriter with pre-encoded FluidPressure payloads.

Usage::

    python bench/bench_bag_writer.py [--messages N] [--chunk-kib K ...] [--compression C ...]

Prints messages/s (best of --repeat runs) for each chunk size and compression, the
bytes per message on disk and the time of close(). Messages are serialised once with
``rclpy.serialization.serialize_message`` before timing (a recorder with a ``raw=True``
subscription receives CDR bytes and never serialises).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path


def _payloads(count: int) -> list[bytes]:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import FluidPressure

    out = []
    for i in range(count):
        msg = FluidPressure()
        msg.header.stamp.sec = 1_700_000_000 + i // 1000
        msg.header.stamp.nanosec = (i % 1000) * 1_000_000
        msg.header.frame_id = "brake_chamber"
        msg.fluid_pressure = 101_325.0 + 250_000.0 * ((i % 500) / 500.0)
        msg.variance = 25.0
        out.append(serialize_message(msg))
    return out


def run_once(root: Path, payloads: list[bytes], messages: int, chunk: int,
             compression: str) -> tuple[float, float, int]:
    from airbrake_ros.bag.writer import BagWriter
    from airbrake_ros.interface import topics

    bag = root / f"bench_{chunk}_{compression}_{time.monotonic_ns()}"
    n_payloads = len(payloads)
    writer = BagWriter(bag, compression=compression, chunk_size_bytes=chunk)
    topic = topics.CHAMBER_PRESSURE
    writer.add_topic(topic, "sensor_msgs/msg/FluidPressure")
    write = writer.write
    t0_ns = 1_700_000_000_000_000_000
    start = time.perf_counter()
    for i in range(messages):
        write(topic, payloads[i % n_payloads], t0_ns + i * 1_000_000)
    elapsed = time.perf_counter() - start
    c0 = time.perf_counter()
    writer.close()
    close_s = time.perf_counter() - c0
    size = writer.storage_path.stat().st_size
    shutil.rmtree(bag)
    return messages / elapsed, close_s, size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--chunk-kib", type=int, nargs="+", default=[16, 32, 64, 1024])
    parser.add_argument("--compression", nargs="+", default=["zstd", "lz4", "none"])
    args = parser.parse_args()

    payloads = _payloads(1000)
    print(f"payload {len(payloads[0])} bytes CDR, {args.messages} messages per run, "
          f"best of {args.repeat}")
    print(f"{'chunk':>8} {'compr':>6} {'msgs/s':>10} {'close ms':>9} {'B/msg':>7}")
    with tempfile.TemporaryDirectory(prefix="bench_bag_") as tmp:
        root = Path(tmp)
        for compression in args.compression:
            for kib in args.chunk_kib:
                best = None
                for _ in range(args.repeat):
                    result = run_once(root, payloads, args.messages, kib * 1024, compression)
                    if best is None or result[0] > best[0]:
                        best = result
                rate, close_s, size = best
                print(f"{kib:>6}Ki {compression:>6} {rate:>10.0f} {close_s * 1e3:>9.1f} "
                      f"{size / args.messages:>7.1f}")


if __name__ == "__main__":
    main()
