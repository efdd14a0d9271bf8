#!/usr/bin/env python3
"""benches/ab-cpu.py: before/after CPU time of bounded conversions on a noisy machine.

    benches/ab-cpu.py RUNS FILE.bvh BIN [BIN ...]

Each run converts FILE with every binary in turn (`convert FILE --keys bounded --tolerance 0.1%`,
output in /dev/shm) and records the wall time and the process's CPU time (user + system, both
threads). Prints per binary the min and median of each. The CPU time moves less with the
machine's other load than the wall time. A binary may be a wrapper script adding flags (e.g.
`--effort fast`).
"""
import resource
import statistics
import subprocess
import sys
import time

if len(sys.argv) < 4:
    sys.exit(__doc__)
runs, bvh, bins = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
res = {b: [] for b in bins}
for _ in range(runs):
    for b in bins:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(
            [b, "convert", bvh, "--keys", "bounded", "--tolerance", "0.1%", "-o", "/dev/shm/ab-cpu.glb"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            check=True,
        )
        wall = (time.perf_counter() - t0) * 1e3
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime) * 1e3
        res[b].append((wall, cpu))
for b in bins:
    w = [x[0] for x in res[b]]
    c = [x[1] for x in res[b]]
    print(
        f"{b:40s} wall min {min(w):7.1f} med {statistics.median(w):7.1f} ms"
        f"   cpu min {min(c):7.1f} med {statistics.median(c):7.1f} ms"
    )
