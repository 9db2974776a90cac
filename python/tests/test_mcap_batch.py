"""MCAP in and out, `vservo.run`, and the Ray batches: `batch.trials` gives the trials.csv rows
of `vservo demo pre-align --trials 8 --seed S` bit for bit, `batch.track` over 4 recordings the
CSVs of 4 `vservo track --mcap` runs."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

import vservo

SEEDS = [(215, 167), (85, 179), (242, 248), (93, 266)]
BLOBS = {"kind": "blobs", "seeds": [list(s) for s in SEEDS], "threshold": 150}


def short_scenario(steps: int = 12) -> dict:
    s = vservo.scenario_dict("pre-align")
    s["control"]["max_steps"] = steps
    return s


@pytest.fixture(scope="module")
def recordings(visp, tmp_path_factory):
    """Four recordings of mire-2 (frames 1-30, 11-40, ... as grey and RGB) written with
    vservo.mcap.Writer, and the frames each holds."""
    d = tmp_path_factory.mktemp("recordings")
    out = []
    for r in range(4):
        path = d / f"mire2-{r}.mcap"
        frames = []
        with vservo.mcap.Writer(path) as w:
            for k, n in enumerate(range(1 + 10 * r, 31 + 10 * r)):
                img = vservo.read_image(visp / f"mire-2/image.{n:04d}.pgm")
                if r == 3:
                    img = np.repeat(img[:, :, None], 3, axis=2)
                stamp = 1_000_000_000 + 33_333_333 * k
                w.write_frame("/camera/image_raw", img, stamp, frame_id="cam")
                w.write_json("/meta", {"frame": n, "r": r}, stamp)
                frames.append((img, stamp))
        out.append((path, frames))
    return out


def test_mcap_writer_and_reader_round_trip_frames(recordings):
    for path, frames in recordings:
        rec = vservo.mcap.open(path)
        topics = {t["topic"]: t for t in rec.topics()}
        assert topics["/camera/image_raw"]["message_count"] == len(frames)
        assert topics["/meta"]["message_count"] == len(frames)
        got = list(rec.frames())
        assert len(got) == len(frames)
        for (img, stamp, topic), (want, want_stamp) in zip(got, frames):
            assert topic == "/camera/image_raw" and stamp == want_stamp
            assert img.dtype == np.uint8 and np.array_equal(img, want)
        assert rec.camera_info() is None
    with pytest.raises(vservo.Error, match="nothing.mcap"):
        vservo.mcap.open("/nonexistent/nothing.mcap")
    with pytest.raises(vservo.Error, match="/nope"):
        list(vservo.mcap.open(recordings[0][0]).frames("/nope"))


def test_blob_tracker_on_recorded_frames_equals_track_mcap(recordings, cli, tmp_path):
    path, _ = recordings[0]
    cfg = tmp_path / "blobs.toml"
    cfg.write_text(f"kind = \"blobs\"\nseeds = {json.dumps(BLOBS['seeds'])}\nthreshold = 150\n")
    cli("track", "--mcap", path, "--config", cfg, "--out", tmp_path / "f.csv")
    want = (tmp_path / "f.csv").read_text().splitlines()
    params = vservo.BlobTracker.default_params("white_dots")
    params["kind"] = {"Gray": {"threshold": 150, "polarity": "Bright"}}
    tr = vservo.BlobTracker(params, preset="white_dots")
    got = [want[0]]
    for k, (img, stamp, _) in enumerate(vservo.mcap.open(path)):
        found = tr.init(img, SEEDS, stamp) if k == 0 else tr.track(img, stamp)
        for i, b in enumerate(found):
            c = b["centroid"]
            got.append(f"{k},{stamp},{i},{c['u_px']:.4f},{c['v_px']:.4f},{b['area_px']:.1f},ok")
    assert got == want


def test_batch_track_over_four_recordings_equals_four_track_mcap_runs(recordings, cli, ray_cluster, tmp_path):
    cfg = tmp_path / "blobs.toml"
    cfg.write_text(f"kind = \"blobs\"\nseeds = {json.dumps(BLOBS['seeds'])}\nthreshold = 150\n")
    want = []
    for path, _ in recordings:
        out = tmp_path / f"{path.stem}.csv"
        cli("track", "--mcap", path, "--config", cfg, "--out", out)
        want.append(out.read_text())
    paths = [p for p, _ in recordings]
    assert vservo.batch.track(paths, BLOBS, out_dir=tmp_path / "batch") == want
    assert vservo.batch.track(paths, cfg) == want
    assert [(tmp_path / "batch" / f"{p.stem}.csv").read_text() for p in paths] == want
    with pytest.raises(vservo.Error, match="seeds"):
        vservo.batch.track(paths[:1], {"kind": "blobs", "seeds": []})


def test_run_returns_the_summary_the_cli_writes(cli, tmp_path):
    s = short_scenario()
    f = tmp_path / "short.json"
    f.write_text(json.dumps(s))
    cli("demo", "pre-align", "--scenario", f, "--seed", "2", "--no-record", "--out", tmp_path / "cli")
    want = json.loads((tmp_path / "cli/summary.json").read_text())

    def deterministic(summary):
        # All but `realtime_factor`: simulated over wall time, different in every run.
        assert summary.pop("realtime_factor") > 0
        return summary

    want = deterministic(want)
    assert deterministic(vservo.run(s, seed=2)) == want
    assert deterministic(vservo.run(f, seed=2, out=tmp_path / "py")) == want
    assert (tmp_path / "py/steps.csv").is_file()
    bad = dict(s, arms=[])
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    p = cli("demo", "pre-align", "--scenario", tmp_path / "bad.json", ok=False)
    with pytest.raises(vservo.Error) as e:
        vservo.run(tmp_path / "bad.json")
    assert "error: " + str(e.value) == p.stderr.strip()
    with pytest.raises(vservo.Error, match="arms"):
        vservo.run(bad)


def test_ray_trials_equal_the_clis_trials_csv_bit_for_bit(cli, ray_cluster, tmp_path):
    s = short_scenario()
    f = tmp_path / "short.json"
    f.write_text(json.dumps(s))
    seed = 7
    cli("demo", "pre-align", "--scenario", f, "--trials", "8", "--seed", seed, "--out", tmp_path / "cli")
    want = (tmp_path / "cli/trials.csv").read_bytes()
    t0 = time.perf_counter()
    rows = vservo.batch.trials(s, range(seed, seed + 8))
    ray_s = time.perf_counter() - t0
    assert len(rows) == 8 and [r["seed"] for r in rows] == [str(seed + k) for k in range(8)]
    assert vservo.batch.to_csv(rows).encode() == want
    vservo.batch.write_csv(rows, tmp_path / "ray.csv")
    assert (tmp_path / "ray.csv").read_bytes() == want
    # The shards of the CLI put together, and a scenario file, give the same rows.
    parts = []
    for i in range(2):
        cli("demo", "pre-align", "--scenario", f, "--trials", "8", "--seed", seed,
            "--shard", f"{i}/2", "--no-record", "--out", tmp_path / f"shard{i}")
        parts.append((tmp_path / f"shard{i}/trials.csv").read_text().splitlines())
    assert "\n".join(parts[0] + parts[1][1:]) + "\n" == want.decode()
    assert vservo.batch.trials(f, [seed + 3])[0] == dict(rows[3], trial="0")
    print(f"8 short trials on Ray (2 CPUs): {ray_s:.2f} s")
