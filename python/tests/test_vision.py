"""The vision bindings against the CLI on the same images: identical numbers (the CLI's CSV
precision), and bad arrays giving TypeError / ValueError."""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np
import pytest

import vservo

MIRE_SEEDS = [(215, 167), (85, 179), (242, 248), (93, 266)]


def csv_rows(path: Path) -> list[str]:
    return path.read_text().splitlines()


def test_blob_tracker_follows_the_mire2_dots_as_track_blobs(visp, cli, tmp_path):
    out = tmp_path / "blobs.csv"
    args = ["track-blobs", "--images", str(visp / "mire-2/image.%04d.pgm"), "--out", out]
    for u, v in MIRE_SEEDS:
        args += ["--seed", f"{u},{v}"]
    cli(*args)
    want = csv_rows(out)
    params = vservo.BlobTracker.default_params("white_dots")
    params["kind"] = {"Gray": {"threshold": 150, "polarity": "Bright"}}
    tr = vservo.BlobTracker(params, preset="white_dots")
    got = [want[0]]
    frames = sorted({int(r.split(",")[0]) for r in want[1:]})
    assert len(frames) > 10
    for k, n in enumerate(frames):
        img = vservo.read_image(visp / f"mire-2/image.{n:04d}.pgm")
        assert img.dtype == np.uint8 and img.ndim == 2
        found = tr.init(img, MIRE_SEEDS) if k == 0 else tr.track(img)
        for i, b in enumerate(found):
            if b["status"] == "tracked":
                c = b["centroid"]
                got.append(f"{n},{i},{c['u_px']:.4f},{c['v_px']:.4f},{b['area_px']:.1f},ok")
            else:
                got.append(f"{n},{i},,,,lost")
    assert got == want


def test_me_line_tracker_follows_the_line_sequence_as_track_line(visp, cli, tmp_path):
    out = tmp_path / "lines.csv"
    cli("track-line", "--images", visp / "line/image.%04d.pgm", "--init", "161,60,275,200", "--out", out)
    want = csv_rows(out)
    tr = vservo.MeLineTracker()
    got = [want[0]]
    numbers = [int(r.split(",")[0]) for r in want[1:]]
    assert len(numbers) > 10
    for k, n in enumerate(numbers):
        img = vservo.read_image(visp / f"line/image.{n:04d}.pgm")
        m = tr.init(img, (161, 60), (275, 200)) if k == 0 else tr.track(img)
        if m["status"] == "tracked":
            a, b, c = m["line"]["a"], m["line"]["b"], m["line"]["c"]
            theta = np.arctan2(b, a)
            got.append(f"{n},{a:.9f},{b:.9f},{c:.6f},{-c:.6f},{theta:.9f},{m['sites']},ok")
        else:
            got.append(f"{n},,,,,,{m.get('sites', 0)},lost")
    assert got == want


def test_detect_tags_finds_the_corners_detect_tags_writes(visp, cli, tmp_path):
    out = tmp_path / "tags.csv"
    pattern = str(visp / "AprilTag/*.pgm")
    cli("detect-tags", "--images", pattern, "--family", "tag36h11", "--out", out)
    want = csv_rows(out)
    det = vservo.TagDetector("tag36h11")
    got = [want[0]]
    for f in sorted(glob.glob(pattern)):
        img = vservo.read_image(f)
        for t in det.detect(img):
            corners = ",".join(f"{x:.4f}" for x in t["corners"].reshape(-1))
            got.append(f"{f},{t['id']},{corners}")
        # The one-off function gives the same tags.
        assert [t["id"] for t in vservo.detect_tags(img)] == [t["id"] for t in det.detect(img)]
    assert len(got) > 1
    assert got == want


def test_vanishing_point_of_two_lines():
    vp = vservo.vanishing_point((1.0, 0.0, -100.0), {"a": 0.0, "b": 1.0, "c": -50.0})
    assert vp["point"] == {"u_px": 100.0, "v_px": 50.0}
    assert not vp["at_infinity"]
    par = vservo.vanishing_point((1.0, 0.0, -100.0), (1.0, 0.0, -200.0))
    assert par["at_infinity"] and par["point"] is None
    with pytest.raises(ValueError, match="l2"):
        vservo.vanishing_point((1.0, 0.0, 0.0), (0.0, 0.0, 1.0))


def test_strided_arrays_give_the_same_result_as_their_contiguous_copy(visp):
    img = vservo.read_image(visp / "mire-2/image.0001.pgm")
    views = [img[::2, ::2], img[::-1, :], np.asfortranarray(img), img[10:200, 20:300]]
    for v in views:
        assert not v.flags.c_contiguous or v.base is not None
        c = np.ascontiguousarray(v)
        seeds = [(v.shape[1] / 2, v.shape[0] / 2)]
        a = vservo.BlobTracker(preset="white_dots").init(v, seeds)
        b = vservo.BlobTracker(preset="white_dots").init(c, seeds)
        assert a == b
    tags = vservo.read_image(sorted(glob.glob(str(visp / "AprilTag/*.pgm")))[0])
    flipped = tags[:, ::-1]
    a = vservo.detect_tags(flipped)
    b = vservo.detect_tags(np.ascontiguousarray(flipped))
    assert [t["id"] for t in a] == [t["id"] for t in b]
    assert all(np.array_equal(x["corners"], y["corners"]) for x, y in zip(a, b))


@pytest.mark.parametrize(
    "bad, error, words",
    [
        (np.zeros((4, 4), dtype=np.float64), TypeError, ["image", "float64", "uint8"]),
        (np.zeros((4, 4), dtype=np.uint16), TypeError, ["image", "uint16"]),
        ([[0, 1], [2, 3]], TypeError, ["image", "numpy.ndarray", "list"]),
        (np.zeros((4, 4, 4), dtype=np.uint8), ValueError, ["image", "shape", "(H, W, 3)"]),
        (np.zeros((0, 4), dtype=np.uint8), ValueError, ["image", "shape"]),
        (np.zeros(16, dtype=np.uint8), ValueError, ["image", "shape"]),
        (np.zeros((2, 2, 2, 3), dtype=np.uint8), ValueError, ["image", "shape"]),
    ],
)
def test_bad_arrays_raise_type_or_value_errors(bad, error, words):
    calls = [
        lambda: vservo.BlobTracker().track(bad),
        lambda: vservo.MeLineTracker().init(bad, (0, 0), (3, 3)),
        lambda: vservo.detect_tags(bad),
        lambda: vservo.measure_object(bad, vservo.Camera(500, 500, 2, 2, 4, 4)),
    ]
    for call in calls:
        with pytest.raises(error) as e:
            call()
        for w in words:
            assert w in str(e.value), str(e.value)


def test_grey_only_and_bad_parameters_name_what_is_wrong():
    rgb = np.zeros((8, 8, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="grey image"):
        vservo.detect_tags(rgb)
    with pytest.raises(ValueError, match="unknown field `min_area`"):
        vservo.BlobTracker({"min_area": 3})
    with pytest.raises(ValueError, match="params"):
        vservo.BlobTracker({"min_area_px": "big"})
    with pytest.raises(vservo.Error, match="min_area_px"):
        vservo.BlobTracker({"min_area_px": -1.0})
    with pytest.raises(vservo.Error, match="tag99h99"):
        vservo.TagDetector("tag99h99")
    with pytest.raises(vservo.Error, match="outside"):
        vservo.BlobTracker().init(np.zeros((8, 8), dtype=np.uint8), [(100, 100)])


def test_camera_errors_are_the_clis_one_line_message(cli, tmp_path):
    bad = tmp_path / "cam.yaml"
    bad.write_text("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3}\n")
    p = cli("demo", "pre-align", "--camera", bad, "--print-scenario", ok=False)
    assert p.returncode != 0
    line = p.stderr.strip()
    assert line.startswith("error: ") and "\n" not in line
    with pytest.raises(vservo.Error) as e:
        vservo.Camera.from_yaml(bad)
    assert str(e.value) == line[len("error: "):]


def test_camera_projects_and_round_trips(tmp_path):
    cam = vservo.Camera(800.0, 810.0, 320.5, 240.25, 640, 480, distortion=[0.1, -0.05, 0.001, 0.002, 0.0])
    u, v = cam.project([0.1, -0.05, 2.0])
    x, y = cam.normalized_from_pixel(u, v)
    assert abs(x - 0.05) < 1e-9 and abs(y + 0.025) < 1e-9
    assert cam.pixel_from_normalized(x, y) == pytest.approx((u, v), abs=1e-9)
    assert cam.project([0.0, 0.0, -1.0]) is None
    assert np.array_equal(cam.k(), [[800.0, 0.0, 320.5], [0.0, 810.0, 240.25], [0.0, 0.0, 1.0]])
    assert vservo.Camera.from_dict(cam.to_dict()).to_dict() == cam.to_dict()
    yaml = tmp_path / "c.yaml"
    yaml.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: c\n"
        "camera_matrix: {rows: 3, cols: 3, data: [800, 0, 320.5, 0, 810, 240.25, 0, 0, 1]}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [0.1, -0.05, 0.001, 0.002, 0]}\n"
    )
    assert vservo.Camera.from_yaml(yaml).to_dict() == cam.to_dict()
    with pytest.raises(vservo.Error):
        vservo.Camera(-1.0, 1.0, 0.0, 0.0, 10, 10)
