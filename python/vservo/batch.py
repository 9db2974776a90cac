"""Batches on a Ray cluster: the Rust side runs one trial or one recording, deterministically;
Ray only schedules. Without Ray the same split is ``vservo demo pre-align --trials N --shard I/N``.

``cluster``: ``None`` uses the Ray session already initialised in this process, or starts a local
one (all cores, shut down afterwards); an address (``"auto"``, ``"ray://host:10001"``) connects to
that cluster. Scenario files, tracker files and recordings must be readable by the workers under
the same paths (a shared file system); dict scenarios and configs travel with the tasks.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from typing import Any, Iterable, Sequence

from . import _native

_REMOTE: dict = {}


def _remote(fn):
    import ray

    if fn not in _REMOTE:
        _REMOTE[fn] = ray.remote(fn)
    return _REMOTE[fn]


def _get(refs: list) -> list:
    """ray.get, re-raising a task's own exception (e.g. vservo.Error with its one-line message)
    instead of Ray's wrapper."""
    import ray

    try:
        return ray.get(refs)
    except ray.exceptions.RayTaskError as e:
        cause = getattr(e, "cause", None)
        if isinstance(cause, BaseException):
            raise cause from None
        raise


def _connect(cluster: str | None) -> bool:
    """Connect to or start Ray; True when this call started (and must stop) it."""
    import ray

    if ray.is_initialized():
        return False
    if cluster is None:
        ray.init(include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=cluster, include_dashboard=False, log_to_driver=False)
    return True


def _scenario_payload(scenario: Any) -> Any:
    """Built-in names stay names; a scenario file is read here, so that it travels as a dict."""
    if isinstance(scenario, (str, os.PathLike)) and os.fspath(scenario) not in ("pre-align", "plug-socket"):
        with open(scenario, encoding="utf-8") as f:
            return json.load(f)
    return scenario


def _trial(scenario: Any, trial: int, seed: int):
    return _native.pre_align_trial_row(scenario, trial, seed)


def _track(path: str, config: Any, topic: str | None) -> str:
    with tempfile.TemporaryDirectory(prefix="vservo-track-") as d:
        out = os.path.join(d, "features.csv")
        _native.track_recording(path, config, out, topic)
        with open(out, encoding="utf-8") as f:
            return f.read()


def trials(scenario: Any, seeds: Iterable[int], cluster: str | None = None) -> list[dict[str, str]]:
    """The ``trials.csv`` rows of a ``vservo demo pre-align`` batch, one Ray task per trial:
    trial ``k`` runs with ``seeds[k]`` (``range(S, S + N)`` gives exactly the rows of
    ``--trials N --seed S``). Each row is a dict column -> the CSV's text, in the CSV's column
    order; ``write_csv`` writes them as ``trials.csv``."""
    payload = _scenario_payload(scenario)
    seeds = [int(s) for s in seeds]
    started = _connect(cluster)
    try:
        task = _remote(_trial)
        refs = [task.remote(payload, k, s) for k, s in enumerate(seeds)]
        results = _get(refs)
    finally:
        if started:
            ray.shutdown()
    return [dict(zip(header, values)) for header, values in results]


def trials_serial(scenario: Any, seeds: Iterable[int]) -> list[dict[str, str]]:
    """``trials`` in this process, one trial after the other (no Ray)."""
    payload = _scenario_payload(scenario)
    out = []
    for k, s in enumerate(seeds):
        header, values = _trial(payload, k, int(s))
        out.append(dict(zip(header, values)))
    return out


def to_csv(rows: Sequence[dict[str, str]]) -> str:
    """The rows as ``trials.csv`` text (header line, then one line per row, as vservo writes it)."""
    buf = io.StringIO()
    if rows:
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(list(rows[0].keys()))
        for r in rows:
            w.writerow(list(r.values()))
    return buf.getvalue()


def write_csv(rows: Sequence[dict[str, str]], path: str | os.PathLike) -> None:
    """Write ``to_csv(rows)`` to ``path``."""
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(to_csv(rows))


def track(
    recordings: Sequence[str | os.PathLike],
    tracker_config: Any,
    topic: str | None = None,
    out_dir: str | os.PathLike | None = None,
    cluster: str | None = None,
) -> list[str]:
    """``vservo track --mcap REC [--topic T] --config CONFIG`` over every recording, one Ray task
    each: the CSV texts in the order of ``recordings`` (written to ``out_dir/<name>.csv`` too when
    given). ``tracker_config``: a tracker file (TOML) or a dict of its content."""
    paths = [os.path.abspath(os.fspath(r)) for r in recordings]
    config = tracker_config if isinstance(tracker_config, dict) else os.path.abspath(os.fspath(tracker_config))
    started = _connect(cluster)
    try:
        task = _remote(_track)
        texts = _get([task.remote(p, config, topic) for p in paths])
    finally:
        if started:
            ray.shutdown()
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        for p, t in zip(paths, texts):
            name = os.path.splitext(os.path.basename(p))[0] + ".csv"
            with open(os.path.join(out_dir, name), "w", encoding="utf-8", newline="") as f:
                f.write(t)
    return texts
