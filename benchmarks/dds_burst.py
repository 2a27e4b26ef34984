"""One participant receiving a burst on many topics per sample, as the recorder does at 16x16.

A publisher process sends one message on each of K topics (reliable, depth
1000, like the lockstep topics), then waits until a subscriber process (raw
keep-all subscriptions on the EventsExecutor, like the recorder) acknowledges
that all K arrived; the time per sample is recorded. ``--hogs H`` starts H
busy-loop processes so the 2 cores are oversubscribed, as in the 16x16 graph.
A sample over 1 s points to a lost datagram that waited for Fast DDS's reliable
repair, which comes with the writer's next heartbeat (3 s by default).
Run: ``python benchmarks/dds_burst.py [--topics 300,700] [--samples 60] [--hogs 0,5]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

from report import write_report

DEPTH = 1000


def _node(role: str, topics: int, samples: int) -> None:
    """Run one side of the burst (a child process)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt64

    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE)
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE)
    rclpy.init()
    node = Node(f'dds_burst_{role}')
    executor = EventsExecutor()
    executor.add_node(node)
    if role == 'pub':
        publishers = [node.create_publisher(UInt64, f'/dds_burst/t{i}', reliable)
                      for i in range(topics)]
        acked = [-1]
        node.create_subscription(UInt64, '/dds_burst/ack',
                                 lambda m: acked.__setitem__(0, m.data), reliable)
        deadline = time.monotonic() + 120
        while not all(p.get_subscription_count() for p in publishers):
            if time.monotonic() > deadline:
                raise SystemExit('the subscriber did not match every topic within 120 s')
            executor.spin_once(timeout_sec=0.05)
        for sample in range(samples):
            start = time.perf_counter()
            for publisher in publishers:
                publisher.publish(UInt64(data=sample))
            deadline = time.monotonic() + 30
            while acked[0] < sample and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            print(f'{time.perf_counter() - start:.6f}', flush=True)
    else:
        counts = [0] * samples
        ack = node.create_publisher(UInt64, '/dds_burst/ack', reliable)

        def on_data(data: bytes) -> None:
            sample = int.from_bytes(data[4:12], 'little')  # CDR LE uint64 after the header
            counts[sample] += 1
            if counts[sample] == topics:
                ack.publish(UInt64(data=sample))
        for i in range(topics):
            node.create_subscription(UInt64, f'/dds_burst/t{i}', on_data, keep_all, raw=True)
        deadline = time.monotonic() + 30 * samples + 120
        while counts[-1] < topics and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    rclpy.shutdown()


def run(topics: int, samples: int, hogs: int) -> list[float]:
    """Seconds per sample for one setting."""
    me = [sys.executable, __file__, '--role']
    hog_processes = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                     for _ in range(hogs)]
    subscriber = subprocess.Popen(me + ['sub', '--topics', str(topics), '--samples',
                                        str(samples)])
    try:
        done = subprocess.run(me + ['pub', '--topics', str(topics), '--samples', str(samples)],
                              capture_output=True, text=True, timeout=60 * samples + 300)
        if done.returncode != 0:
            raise SystemExit(done.stderr.strip().splitlines()[-1])
        subscriber.wait(timeout=60)
        return [float(line) for line in done.stdout.split()]
    finally:
        for process in [subscriber] + hog_processes:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=10)


def main() -> None:
    """Run every (topics, hogs) pair and write reports/dds_burst.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--topics', default='300,700', help='comma-separated K')
    parser.add_argument('--samples', type=int, default=60)
    parser.add_argument('--hogs', default='0,5', help='comma-separated busy processes')
    parser.add_argument('--role', choices=('pub', 'sub'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        _node(args.role, int(args.topics), args.samples)
        return
    rows, data = [], {}
    for hogs in [int(v) for v in args.hogs.split(',')]:
        for topics in [int(v) for v in args.topics.split(',')]:
            times = sorted(run(topics, args.samples, hogs))
            data[f'{topics}_{hogs}'] = times
            rows.append([topics, hogs, args.samples, f'{1e3 * times[len(times) // 2]:.1f}',
                         f'{1e3 * times[int(0.9 * len(times))]:.1f}', f'{1e3 * times[-1]:.0f}',
                         sum(t > 1.0 for t in times)])
    write_report('dds_burst', 'One subscriber participant, one message per topic per sample',
                 ['topics', 'busy processes', 'samples', 'median ms', 'p90 ms', 'max ms',
                  'samples over 1 s'], rows,
                 notes=['Reliable depth-1000 writers in one process, raw keep-all readers on '
                        'the EventsExecutor in another, localhost discovery.'], data=data)


if __name__ == '__main__':
    main()
