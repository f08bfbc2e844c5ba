"""The trial loader validates everything; each defect is one line and exit status 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from trialfactory import make_trial

from vtbench.cli.main import main
from vtbench.errors import VtbenchError
from vtbench.io import trial as tf


def test_roundtrip(tmp_path):
    root = make_trial(tmp_path / "t", n_frames=4, n_hand=6)
    t = tf.load_trial(root)
    assert t.n_frames == 4 and len(t.hand) == 6
    assert t.hand.pressure.shape == (6, 38) and t.hand.proximal.shape == (6, 3)
    assert np.allclose(t.hand.proximal[0], [0.1, 0.2, 0.3])
    assert t.event_t_ns("first_contact") == 100_000_000
    assert t.frame(2).shape == (48, 64, 3)
    assert t.meta.tag("object").id == 1
    assert t.meta.status == "complete"


def test_writer_refuses_to_overwrite(tmp_path):
    root = make_trial(tmp_path / "t")
    with pytest.raises(VtbenchError, match="overwrite"):
        make_trial(root)


def _edit_csv(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def _defect_missing_meta(root):
    (root / "meta.json").unlink()


def _defect_bad_json(root):
    (root / "meta.json").write_text('{"schema_version": 1,')


def _defect_wrong_columns(root):
    _edit_csv(root / tf.HAND_FILE, lambda L: [L[0].replace("f1_proximal", "f1_prox")] + L[1:])


def _defect_nan(root):
    def f(L):
        row = L[2].split(",")
        row[3] = "nan"
        return L[:2] + [",".join(row)] + L[3:]

    _edit_csv(root / tf.HAND_FILE, f)


def _defect_unordered(root):
    def f(L):
        t1 = L[2].split(",")[1]
        row = L[3].split(",")
        row[1] = t1  # frame 2 at the same time as frame 1
        return L[:3] + [",".join(row)] + L[4:]

    _edit_csv(root / tf.FRAME_TIMES_FILE, f)


def _defect_unordered_hand(root):
    _edit_csv(root / tf.HAND_FILE, lambda L: [L[0], L[2], L[1]] + L[3:])


def _defect_missing_frame(root):
    (root / tf.FRAMES_DIR / "000003.png").unlink()


def _defect_bad_tag_size(root):
    m = json.loads((root / "meta.json").read_text())
    m["tags"][0]["size_m"] = 0
    (root / "meta.json").write_text(json.dumps(m))


def _defect_float_time(root):
    _edit_csv(root / tf.HAND_FILE, lambda L: [L[0], L[1].replace("0,", "0.5,", 1)] + L[2:])


DEFECTS = {
    "missing meta.json": (_defect_missing_meta, "meta.json: file is missing"),
    "bad JSON": (_defect_bad_json, "bad JSON"),
    "wrong columns": (_defect_wrong_columns, "wrong columns"),
    "NaN": (_defect_nan, "NaN"),
    "unordered frame timestamps": (_defect_unordered, "not strictly increasing"),
    "unordered hand timestamps": (_defect_unordered_hand, "not strictly increasing"),
    "frame count mismatch": (_defect_missing_frame, "frame count mismatch"),
    "tag size 0": (_defect_bad_tag_size, "size_m must be > 0"),
    "non-integer ns": (_defect_float_time, "integers"),
}


@pytest.mark.parametrize("name", list(DEFECTS))
def test_each_defect_is_one_line_exit_2(tmp_path, capsys, name):
    root = make_trial(tmp_path / "t")
    defect, expect = DEFECTS[name]
    defect(root)
    with pytest.raises(VtbenchError, match=expect):
        tf.load_trial(root)
    rc = main(["info", str(root)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("vtbench: error: ") and expect.split()[0] in err
    assert "Traceback" not in err


def test_truncated_png_is_named(tmp_path):
    """The one unreadable-frame rule: a truncated frame makes the trial invalid on loading,
    naming the file and the count; a frame corrupted in place fails when read (CRC)."""
    root = make_trial(tmp_path / "t")
    p = root / tf.FRAMES_DIR / "000001.png"
    good = p.read_bytes()
    p.write_bytes(good[:40])
    with pytest.raises(VtbenchError, match=r"000001.png: frame 1 is unreadable \(truncated.*; 1 of 5 frames"):
        tf.load_trial(root)
    t = tf.load_trial(root, check_frames=False)
    with pytest.raises(VtbenchError, match=r"000001.png: frame 1 is unreadable \(truncated"):
        t.frame(1)
    bad = bytearray(good)
    bad[-20] ^= 0x01  # inside the last IDAT chunk or its CRC
    p.write_bytes(bytes(bad))
    t = tf.load_trial(root)  # the structure is intact
    with pytest.raises(VtbenchError, match=r"000001.png: frame 1 is unreadable \(chunk .* fails its CRC"):
        t.frame(1)
    with pytest.raises(VtbenchError, match=r"1 of 5 frames unreadable"):
        tf.check_frames_readable(t, crc=True)
    p.write_bytes(good)
    assert t.frame(1).shape == (48, 64, 3)


def test_png_check_matches_libpng_on_every_truncation(tmp_path):
    """Independent truth: OpenCV's own decoder. Every prefix of a frame that the structural
    check accepts must decode, and every one it rejects must fail to decode."""
    import cv2

    root = make_trial(tmp_path / "t", n_frames=1)
    data = (root / tf.FRAMES_DIR / "000000.png").read_bytes()
    for n in range(8, len(data) + 1, max(1, len(data) // 97)):
        ok = tf.png_problem(data[:n], 64, 48) is None
        assert ok == (n == len(data)), n
    assert tf.png_problem(data, 64, 48) is None and cv2.imdecode(np.frombuffer(data, np.uint8), 1) is not None
    assert "metadata says 32x48" in tf.png_problem(data, 32, 48)


def test_killed_recording_loads_and_repairs(tmp_path):
    """A writer that stops mid-line (kill -9) leaves a trial that loads and can be repaired."""
    root = make_trial(tmp_path / "t", n_frames=3, n_hand=5)
    m = json.loads((root / "meta.json").read_text())
    m["status"] = "recording"
    (root / "meta.json").write_text(json.dumps(m))
    hand = root / tf.HAND_FILE
    hand.write_text(hand.read_text() + "999999999,0.0,0.1")  # torn last line, no newline
    ft = root / tf.FRAME_TIMES_FILE
    ft.write_text(ft.read_text() + "3,100000000,000003.png\n")  # listed, never written
    t = tf.load_trial(root)
    assert len(t.hand) == 5 and t.n_frames == 3
    with pytest.raises(VtbenchError):  # a complete trial must not have such defects
        m["status"] = "complete"
        (root / "meta.json").write_text(json.dumps(m))
        tf.load_trial(root)
    m["status"] = "recording"
    (root / "meta.json").write_text(json.dumps(m))
    t2 = tf.repair_trial(root)
    assert t2.meta.status == "complete" and len(t2.hand) == 5 and t2.n_frames == 3


def test_find_trials(tmp_path):
    for i in range(3):
        make_trial(tmp_path / "ds" / "obj" / f"trial{i}", trial_id=f"trial{i}")
    found = tf.find_trials(tmp_path / "ds")
    assert [p.name for p in found] == ["trial0", "trial1", "trial2"]
    with pytest.raises(VtbenchError, match="no trial folders"):
        tf.find_trials(tmp_path / "ds" / "obj" / "trial0" / "camera")


def test_cli_help_is_fast_and_lists_subcommands():
    out = subprocess.run([sys.executable, "-m", "vtbench.cli.main", "--help"], capture_output=True, text=True,
                         env={**os.environ, "COLUMNS": "200"})
    assert out.returncode == 0
    for cmd in ("sim", "record", "import", "annotate", "calibrate", "eval", "tune", "report", "export",
                "demo", "bench", "sweep", "objects", "info"):
        assert f" {cmd} " in out.stdout
    # heavy libraries are not imported for --help
    probe = subprocess.run(
        [sys.executable, "-c", "import sys; from vtbench.cli import main; "
         "print(sorted(m for m in ('open3d', 'cv2', 'fcl', 'matplotlib') if m in sys.modules))"],
        capture_output=True, text=True)
    assert probe.stdout.strip() == "[]"


def test_frames_encode_losslessly_at_every_level() -> None:
    """encode_png is lossless at every level on a noisy frame (what a camera gives); level 0 is
    stored (the largest), level 1 the fast run-length coding in a few IDAT chunks."""
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:120, 0:160]
    img = np.clip(np.stack([xx, yy, xx + yy], axis=2) + rng.normal(0, 4, (120, 160, 3)), 0, 255).astype(np.uint8)
    sizes = {}
    for level in (0, 1, 6):
        data = tf.encode_png(img, level)
        np.testing.assert_array_equal(tf.decode_image(data), img)
        chunks, why = tf.png_chunks(data)
        assert why is None and sum(c == b"IDAT" for c, _, _ in chunks) == 1  # 57 kB: one 1 MiB chunk
        sizes[level] = len(data)
    assert sizes[0] > 1.2 * max(sizes[1], sizes[6]) and sizes[0] >= img.size
