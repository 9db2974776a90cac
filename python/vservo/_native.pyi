"""Type stubs of vservo's native module (the Rust bindings); see the package docstring."""

from __future__ import annotations

import os
from typing import Any, Iterator, Sequence

import numpy as np
import numpy.typing as npt

Image = npt.NDArray[np.uint8]
"""A frame: uint8, H x W (grey) or H x W x 3 (RGB)."""
Matrix = npt.NDArray[np.float64]
Path = str | os.PathLike[str]

class Error(ValueError):
    """An error reported by vservo; the message is the command line's one-line error."""

class Camera:
    """A pinhole camera: intrinsics (pixels), OpenCV distortion [k1, k2, p1, p2, k3], image size.
    Camera frame x right, y down, z forward; pixel centres at integer coordinates."""
    def __init__(self, fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                 distortion: Sequence[float] | None = None) -> None: ...
    @staticmethod
    def from_yaml(path: Path) -> Camera:
        """The camera of a ROS camera_info YAML file."""
    @staticmethod
    def from_dict(d: dict[str, Any]) -> Camera:
        """From the serde fields fx_px, fy_px, cx_px, cy_px, distortion, width_px, height_px."""
    def to_dict(self) -> dict[str, Any]: ...
    def k(self) -> Matrix:
        """The 3 x 3 intrinsic matrix."""
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    def project(self, point_cam: Sequence[float]) -> tuple[float, float] | None:
        """Pixel (with distortion) of a camera-frame point (metres); None behind the camera."""
    def pixel_from_normalized(self, x: float, y: float) -> tuple[float, float]: ...
    def normalized_from_pixel(self, u: float, v: float) -> tuple[float, float] | None: ...

class BlobTracker:
    """Blobs seeded in a first frame and tracked frame to frame. params: BlobParams fields over
    the preset ("default": green markers, "white_dots")."""
    def __init__(self, params: dict[str, Any] | None = None, preset: str = "default") -> None: ...
    @staticmethod
    def default_params(preset: str = "default") -> dict[str, Any]: ...
    def params(self) -> dict[str, Any]: ...
    def init(self, image: Image, seeds: Sequence[tuple[float, float]], stamp_ns: int = 0) -> list[dict[str, Any]]:
        """Blob dicts (centroid {u_px, v_px}, area_px, soft_area_px, bbox, circularity,
        mean_intensity, status "tracked") or {"status": "lost", "reason": ...}, in seed order."""
    def track(self, image: Image, stamp_ns: int = 0) -> list[dict[str, Any]]: ...
    def __len__(self) -> int: ...

class MeLineTracker:
    """One straight edge tracked by moving edges; params: MeParams fields (the [me] table)."""
    def __init__(self, params: dict[str, Any] | None = None) -> None: ...
    @staticmethod
    def default_params() -> dict[str, Any]: ...
    def init(self, image: Image, p1: tuple[float, float], p2: tuple[float, float], stamp_ns: int = 0) -> dict[str, Any]:
        """A line dict: line {a, b, c} (a u + b v + c = 0), extremities, sites, scale_px, status."""
    def track(self, image: Image, stamp_ns: int = 0) -> dict[str, Any]: ...

class TagDetector:
    """An AprilTag detector for one family (build once, detect many)."""
    def __init__(self, family: str = "tag36h11", decimate: float = 1.0, min_decision_margin: float = 20.0) -> None: ...
    def detect(self, image: Image) -> list[dict[str, Any]]:
        """Dicts id, corners (4 x 2, the library's order), centre, hamming, decision_margin."""

def detect_tags(image: Image, family: str = "tag36h11", decimate: float = 1.0,
                min_decision_margin: float = 20.0) -> list[dict[str, Any]]: ...
def measure_object(image: Image, camera: Camera, params: dict[str, Any] | None = None,
                   preset: str = "plug", roi: tuple[int, int, int, int] | None = None) -> dict[str, Any]:
    """Object features of one coloured object in an RGB frame (centerline, tip, terminal, ...)."""
def vanishing_point(l1: Any, l2: Any) -> dict[str, Any]:
    """Vanishing point of two pixel lines (a, b, c) or {a, b, c}."""
def render_plug(camera: Camera, cam_from_plug: Any, noise_sigma_grey: float = 0.0,
                seed: int = 1) -> tuple[Image, tuple[float, float]]:
    """A rendered RGB frame of the plug at cam_from_plug (4 x 4); also (axis_start_z_m, terminal_z_m)."""
def read_image(path: Path) -> Image:
    """An image file (PNG, PGM/PPM, JPEG) as vservo reads it."""

def point_interaction(x: float, y: float, depth_m: float) -> Matrix:
    """2 x 6 interaction matrix of a normalised point."""
def point_interaction_px(camera: Camera, u: float, v: float, depth_m: float) -> Matrix:
    """2 x 6 interaction matrix of a pixel point (Eq. 19 of dual-arm-multicamera-ibvs)."""
def line_interaction_px(camera: Camera, c: tuple[float, float], z_c_m: float,
                        t: tuple[float, float], z_t_m: float, theta_rad: float) -> Matrix:
    """2 x 6 interaction matrix (rho, theta) of a line through two pixels (Eq. 38)."""
def depth_independent_interaction(kind: str, x_ee: Sequence[float], m: Any, base_from_ee: Any,
                                  y: Sequence[float]) -> Matrix:
    """A (2 x 6) of Eq. 6 of uncalibrated-peg-in-hole; kind "point" or "direction" (vanishing point)."""

class Chain:
    """A serial chain of a URDF file."""
    @staticmethod
    def from_urdf(path: Path, base_link: str, tip_link: str) -> Chain: ...
    @property
    def dof(self) -> int: ...
    @property
    def joint_names(self) -> list[str]: ...
    def forward(self, q: Sequence[float]) -> Matrix:
        """base_from_tip, 4 x 4."""
    def jacobian(self, q: Sequence[float]) -> Matrix:
        """6 x n geometric Jacobian (v, omega; base frame, at the tip)."""
    def lower_limits(self) -> Matrix: ...
    def upper_limits(self) -> Matrix: ...

def ibvs_step(jacobian: Any, error: Sequence[float], q: Sequence[float], chain: Chain,
              options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One IBVS step with joint-limit avoidance: qdot_rad_s, saturation_scale, jacobian_rank."""

class FeatureEstimator:
    """The adaptive parameter estimate of one feature (uncalibrated-peg-in-hole, Eq. 12-16)."""
    def __init__(self, kind: str, x_ee: Sequence[float], m0: Any, fixed: int = 11, window: int = 10) -> None: ...
    def theta(self) -> Matrix: ...
    def m_hat(self) -> Matrix: ...
    def depth_hat(self, base_from_ee: Any) -> float: ...
    def control_term(self, base_from_ee: Any, y: Sequence[float], dy: Sequence[float], k1: float) -> Matrix: ...
    def record(self, base_from_ee: Any, y: Sequence[float]) -> None: ...
    def samples(self) -> int: ...
    def update(self, base_from_ee: Any, y: Sequence[float], dy: Sequence[float], twist: Sequence[float],
               gains: dict[str, float], dt_s: float) -> None: ...

def scenario_dict(name: str = "pre-align") -> dict[str, Any]:
    """A built-in pre-alignment scenario as a dict (what --print-scenario prints)."""
def run_pre_align(scenario: Any, seed: int, out: Path) -> dict[str, Any]: ...
def pre_align_trial_row(scenario: Any, trial: int, seed: int) -> tuple[list[str], list[str]]:
    """trials.csv header and row of one trial of a demo pre-align batch."""
def track_recording(input: Path, config: Any, out: Path, topic: str | None = None) -> tuple[int, int]:
    """vservo track --mcap: the CSV to out; (frames, lost)."""

class Frames:
    """Frames of one image topic: iterate for (image, stamp_ns, topic)."""
    @property
    def topic(self) -> str: ...
    def __iter__(self) -> Iterator[tuple[Image, int, str]]: ...
    def __next__(self) -> tuple[Image, int, str]: ...

class Recording:
    """An MCAP recording opened for reading."""
    @property
    def path(self) -> str: ...
    def topics(self) -> list[dict[str, Any]]: ...
    def frames(self, topic: str | None = None) -> Frames: ...
    def __iter__(self) -> Iterator[tuple[Image, int, str]]: ...
    def camera_info(self, topic: str | None = None) -> dict[str, Any] | None: ...

def mcap_open(path: Path) -> Recording: ...

class Writer:
    """An MCAP file being written; a context manager (close() writes the summary)."""
    def __init__(self, path: Path) -> None: ...
    def write_frame(self, topic: str, image: Image, stamp_ns: int, frame_id: str = "camera",
                    compression: str = "raw") -> None: ...
    def write_json(self, topic: str, value: Any, log_time_ns: int, schema_name: str = "json",
                   json_schema: Any = None) -> None: ...
    def close(self) -> None: ...
    def __enter__(self) -> Writer: ...
    def __exit__(self, *args: Any) -> bool: ...
