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
        vservo.BlobTracker(preset="white_dots").init(np.zeros((8, 8), dtype=np.uint8), [(100, 100)])
    # Seeds as lists or an N x 2 array work like tuples.
    img = np.zeros((8, 8), dtype=np.uint8)
    assert vservo.BlobTracker(preset="white_dots").init(img, np.array([[3.0, 3.0]])) == \
        vservo.BlobTracker(preset="white_dots").init(img, [(3, 3)])
    with pytest.raises(ValueError, match=r"seeds\[0\]: 3 values"):
        vservo.BlobTracker().init(img, [[1, 2, 3]])
    with pytest.raises(vservo.Error, match="RGB"):
        vservo.BlobTracker().track(np.zeros((8, 8), dtype=np.uint8))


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


def plug_pose(centre, in_plane_deg, mid_z):
    """cam_from_plug: the plug's axis in the image plane at `in_plane_deg` from +u, its tip mark
    facing the camera, the body's middle at `centre` (metres)."""
    a = np.radians(in_plane_deg)
    d = np.array([np.cos(a), np.sin(a), 0.0])
    x = np.array([0.0, 0.0, -1.0])
    y = np.cross(d, x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, y, d])
    t[:3, 3] = np.asarray(centre) - mid_z * d
    return t


def test_measure_object_on_rendered_plug_frames_equals_track_mcap(cli, tmp_path):
    cam = vservo.Camera(554.2562584220407, 554.2562584220407, 319.5, 239.5, 640, 480)
    _, (z0, z1) = vservo.render_plug(cam, np.eye(4))
    mid = 0.5 * (z0 + z1)
    rec = tmp_path / "plug.mcap"
    frames = []
    with vservo.mcap.Writer(rec) as w:
        for k in range(3):
            pose = plug_pose([-0.05 + 0.02 * k, 0.01, 0.45], 15.0 + 5.0 * k, mid)
            img, _ = vservo.render_plug(cam, pose, noise_sigma_grey=1.0, seed=5 + k)
            assert img.shape == (480, 640, 3) and img.dtype == np.uint8
            stamp = 1000 + k * 33_000_000
            w.write_frame("/cam/image_raw", img, stamp)
            frames.append((img, stamp))
    cfg = tmp_path / "object.toml"
    cfg.write_text('kind = "object"\n')
    cli("track", "--mcap", rec, "--config", cfg, "--out", tmp_path / "o.csv")
    want = (tmp_path / "o.csv").read_text().splitlines()
    nominal = vservo.Camera(640.0, 640.0, 320.0, 240.0, 640, 480)

    def pt(p):
        return f"{p['Tracked']['u_px']:.4f},{p['Tracked']['v_px']:.4f}" if "Tracked" in p else ","

    got = [want[0]]
    for k, (img, stamp) in enumerate(frames):
        m = vservo.measure_object(img, nominal)
        assert m["status"] == "tracked", m
        cl = m["centerline"]
        partial = {None: "", "TouchesBorder": "border", "EdgesNotFound": "no_edges"}.get(
            m["partial"], "too_short")
        got.append(
            f"{k},{stamp},{cl['rho_px']:.6f},{cl['theta_rad']:.9f},{m['centroid']['u_px']:.4f},"
            f"{m['centroid']['v_px']:.4f},{pt(m['tip'])},{pt(m['terminal'])},{m['area_px']:.1f},"
            f"{m['length_px']:.3f},{m['width_px']:.3f},{partial},ok")
    assert got == want
