"""Benchmarks of the recorder's paths: bridge message validation, the UDP bridge on loopback,
and raw frame writing (PNG, level 1) through ``TrialWriter``. The rig needs 40 Hz of hand
messages and 30 fps of 640x480 frames; these figures say how much headroom there is."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.io.trial import CameraInfo, HandInfo, ObjectRef, TrialMeta, TrialWriter, encode_png
from vtbench.record.bridge import BridgeSender, HandBridge, hand_message, parse_hand_message
from vtbench.record.camera import FrameSpool


def bench_record(n_messages: int = 2000, n_frames: int = 30, rate_hz: float = 1000.0, seed: int = 0) -> dict[str, Any]:
    """Figures: messages/s of ``parse_hand_message``; UDP loopback at ``rate_hz`` (accepted
    fraction, latency median/p99 in ms from send to arrival); frames/s of ``add_frame`` for
    640x480 BGR noise+gradient images (PNG level 1, incl. the CSV flush)."""
    rng = np.random.default_rng(seed)
    msgs = [json.dumps(hand_message(rng.uniform(0, 1, 3), rng.uniform(0, 1, 3), rng.normal(0, 20, 38),
                                    rng.uniform(size=38) > 0.8, seq=i)) for i in range(n_messages)]
    t0 = time.perf_counter()
    for i, m in enumerate(msgs):
        parse_hand_message(m, i)
    t_parse = time.perf_counter() - t0

    lat = []
    with HandBridge("udp://127.0.0.1:0") as br, BridgeSender(f"udp://127.0.0.1:{br.port}") as s:
        start = time.monotonic()
        n_udp = min(n_messages, int(rate_hz * 1.0))
        sent_at = {}
        for i in range(n_udp):
            d = json.loads(msgs[i])
            d["t_ns"] = time.monotonic_ns()
            sent_at[i] = d["t_ns"]
            s.send(d)
            wait = start + (i + 1) / rate_hz - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        deadline = time.monotonic() + 2.0
        while br.snapshot().accepted < n_udp and time.monotonic() < deadline:
            time.sleep(0.01)
        while not br.samples.empty():
            smp = br.samples.get_nowait()
            if smp.sender_t_ns is not None:
                lat.append((smp.recv_ns - smp.sender_t_ns) / 1e6)
        accepted = br.snapshot().accepted

    cam = CameraInfo(640, 480, np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]), np.zeros(5))
    img = np.clip(rng.normal(128, 20, (480, 640, 3)) + np.linspace(0, 60, 640)[None, :, None], 0, 255).astype(np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        w = TrialWriter(Path(tmp) / "t", TrialMeta("b", "record", ObjectRef("bench"), cam, HandInfo(), []))
        t0 = time.perf_counter()
        for i in range(n_frames):
            w.add_frame(i + 1, img)
        w.flush()
        t_frames = time.perf_counter() - t0
        w.close()
        # the recorder's path: PNG encoding in 2 worker threads, written in order
        from concurrent.futures import ThreadPoolExecutor

        w2 = TrialWriter(Path(tmp) / "t2", TrialMeta("b", "record", ObjectRef("bench"), cam, HandInfo(), []))
        t0 = time.perf_counter()
        with ThreadPoolExecutor(2) as pool:
            futs = [pool.submit(encode_png, img)
                    for _ in range(n_frames)]
            for i, f in enumerate(futs):
                w2.add_frame_png(i + 1, f.result())
        w2.flush()
        t_pool = time.perf_counter() - t0
        w2.close()
    lat_a = np.array(lat) if lat else np.array([np.nan])
    return {**bench_write_policy(n_lines=20 * n_messages, n_frames=n_frames, seed=seed),
        "parse_messages_per_s": n_messages / t_parse,
        "udp_rate_hz": rate_hz,
        "udp_sent": n_udp,
        "udp_accepted_fraction": accepted / n_udp,
        "udp_latency_ms_median": float(np.median(lat_a)),
        "udp_latency_ms_p99": float(np.percentile(lat_a, 99)),
        "png_frames_per_s_640x480": n_frames / t_frames,
        "png_frames_per_s_640x480_2_encoders": n_frames / t_pool,
    }


def bench_write_policy(n_lines: int = 40000, n_frames: int = 30, n_fsync: int = 50, seed: int = 0) -> dict[str, float]:
    """CPU cost of the recorder's crash-safety policy against its baselines, same run
    (``time.process_time``): a hand CSV line (integer pressures) appended with one ``os.write``
    on an ``O_APPEND`` descriptor (what ``TrialWriter`` does) vs. through a buffered text file
    flushed every 0.5 s (the old policy); one ``fsync`` of a CSV; a raw 640x480 frame written to
    the spool and removed (``FrameSpool``) vs. the PNG level-1 encoding it protects."""
    import os

    rng = np.random.default_rng(seed)
    row = [str(10**12)] + ["0.0"] * 7 + [repr(float(v)) for v in rng.integers(-5, 2, 38)] + ["0"] * 38
    line = ",".join(row) + "\n"
    data = line.encode()
    img = np.clip(rng.normal(128, 2, (480, 640, 3)) + np.linspace(0, 100, 640)[None, :, None], 0, 255).astype(np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        with open(Path(tmp) / "buffered.csv", "w") as fh:
            t0 = time.process_time()
            for i in range(n_lines):
                fh.write(line)
                if i % 20 == 19:  # 0.5 s at 40 Hz
                    fh.flush()
            t_buffered = time.process_time() - t0
        fd = os.open(Path(tmp) / "append.csv", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
        t0 = time.process_time()
        for _ in range(n_lines):
            os.write(fd, data)
        t_append = time.process_time() - t0
        t0 = time.process_time()
        for _ in range(n_fsync):
            os.write(fd, data)
            os.fsync(fd)
        t_fsync = time.process_time() - t0
        os.close(fd)
        spool = FrameSpool(Path(tmp) / "spool")
        t0 = time.process_time()
        for i in range(n_frames):
            spool.put(i, img)
            spool.remove(i)
        t_spool = time.process_time() - t0
        t0 = time.process_time()
        for _ in range(n_frames):
            encode_png(img, 1)
        t_png = time.process_time() - t0
    return {
        "csv_line_us_os_write": 1e6 * t_append / n_lines,
        "csv_line_us_buffered": 1e6 * t_buffered / n_lines,
        "csv_line_os_write_over_buffered": t_append / max(t_buffered, 1e-12),
        "fsync_us_cpu": 1e6 * t_fsync / n_fsync,
        "spool_ms_per_frame": 1e3 * t_spool / n_frames,
        "png1_ms_per_frame": 1e3 * t_png / n_frames,
        "spool_over_png1": t_spool / max(t_png, 1e-12),
    }
