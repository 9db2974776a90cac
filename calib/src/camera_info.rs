//! Camera files in the ROS `camera_info` YAML format (as written by `camera_calibration` and read
//! by `camera_info_manager`).
//!
//! Fields: `image_width`, `image_height`, `camera_name`, `camera_matrix` (3×3), `distortion_model`
//! (`plumb_bob` or `rational_polynomial` with its extra terms zero), `distortion_coefficients`
//! (1×5), `rectification_matrix` (3×3), `projection_matrix` (3×4). Every missing or malformed
//! field is reported with its name and the file.

use crate::camera::{Camera, Distortion};
use crate::error::{CalibError, Result};
use serde_yaml::Value;
use std::path::{Path, PathBuf};

/// A camera together with the name it carries in its `camera_info` file.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// `camera_name` of the file.
    pub camera_name: String,
    /// The camera model.
    pub camera: Camera,
}

fn field_err(path: &Path, field: &str, problem: impl Into<String>) -> CalibError {
    CalibError::CameraFileField {
        path: path.to_path_buf(),
        field: field.to_string(),
        problem: problem.into(),
    }
}

fn get<'a>(root: &'a Value, path: &Path, field: &str) -> Result<&'a Value> {
    root.get(field)
        .ok_or_else(|| field_err(path, field, "missing"))
}

fn get_u32(root: &Value, path: &Path, field: &str) -> Result<u32> {
    let v = get(root, path, field)?;
    v.as_u64()
        .and_then(|n| u32::try_from(n).ok())
        .filter(|&n| n > 0)
        .ok_or_else(|| {
            field_err(
                path,
                field,
                format!("expected a positive integer, found {}", short(v)),
            )
        })
}

fn short(v: &Value) -> String {
    let s = serde_yaml::to_string(v).unwrap_or_default();
    let s = s.trim().replace('\n', " ");
    if s.len() > 40 {
        format!("{}...", &s[..40])
    } else {
        s
    }
}

fn get_matrix(root: &Value, path: &Path, field: &str, rows: u64, cols: u64) -> Result<Vec<f64>> {
    let m = get(root, path, field)?;
    for (key, want) in [("rows", rows), ("cols", cols)] {
        let name = format!("{field}.{key}");
        let got = m
            .get(key)
            .ok_or_else(|| field_err(path, &name, "missing"))?;
        if got.as_u64() != Some(want) {
            return Err(field_err(
                path,
                &name,
                format!("expected {want}, found {}", short(got)),
            ));
        }
    }
    let name = format!("{field}.data");
    let data = m
        .get("data")
        .ok_or_else(|| field_err(path, &name, "missing"))?;
    let seq = data
        .as_sequence()
        .ok_or_else(|| field_err(path, &name, "expected a list of numbers"))?;
    let n = (rows * cols) as usize;
    if seq.len() != n {
        return Err(field_err(
            path,
            &name,
            format!("expected {n} numbers, found {}", seq.len()),
        ));
    }
    seq.iter()
        .enumerate()
        .map(|(i, x)| {
            x.as_f64().filter(|f| f.is_finite()).ok_or_else(|| {
                field_err(
                    path,
                    &name,
                    format!("element {i} is not a finite number: {}", short(x)),
                )
            })
        })
        .collect()
}

impl CameraInfo {
    /// Parse the YAML text of a camera file; `path` only names the source in errors.
    pub fn from_yaml_str(text: &str, path: &Path) -> Result<Self> {
        let root: Value = serde_yaml::from_str(text)
            .map_err(|e| field_err(path, "<document>", format!("not valid YAML: {e}")))?;
        if !root.is_mapping() {
            return Err(field_err(
                path,
                "<document>",
                "expected a YAML mapping of camera_info fields",
            ));
        }
        let width = get_u32(&root, path, "image_width")?;
        let height = get_u32(&root, path, "image_height")?;
        let camera_name = match root.get("camera_name") {
            None => String::new(),
            Some(v) => v
                .as_str()
                .map(str::to_string)
                .ok_or_else(|| field_err(path, "camera_name", "expected a string"))?,
        };
        let k = get_matrix(&root, path, "camera_matrix", 3, 3)?;
        let model = get(&root, path, "distortion_model")?
            .as_str()
            .ok_or_else(|| field_err(path, "distortion_model", "expected a string"))?
            .to_string();
        let dist_node = get(&root, path, "distortion_coefficients")?;
        let ncoef = dist_node.get("cols").and_then(Value::as_u64).unwrap_or(5);
        let d = match model.as_str() {
            "plumb_bob" => get_matrix(&root, path, "distortion_coefficients", 1, 5)?,
            "rational_polynomial" => {
                let d = get_matrix(&root, path, "distortion_coefficients", 1, ncoef.max(8))?;
                if d[5..].iter().any(|c| *c != 0.0) {
                    return Err(field_err(
                        path,
                        "distortion_coefficients",
                        "rational_polynomial terms k4..k6 are not supported (must be 0)",
                    ));
                }
                d
            }
            other => {
                return Err(field_err(
                    path,
                    "distortion_model",
                    format!("unsupported model `{other}` (plumb_bob or rational_polynomial)"),
                ))
            }
        };
        if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(field_err(
                path,
                "camera_matrix",
                "expected [fx 0 cx; 0 fy cy; 0 0 1] (no skew)",
            ));
        }
        let camera = Camera {
            fx_px: k[0],
            fy_px: k[4],
            cx_px: k[2],
            cy_px: k[5],
            distortion: Distortion {
                k1: d[0],
                k2: d[1],
                p1: d[2],
                p2: d[3],
                k3: d[4],
            },
            width_px: width,
            height_px: height,
        };
        camera
            .validate()
            .map_err(|e| field_err(path, "camera_matrix", e.to_string()))?;
        Ok(CameraInfo {
            camera_name,
            camera,
        })
    }

    /// Read a camera file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| CalibError::CameraFileRead {
            path: PathBuf::from(path),
            source,
        })?;
        Self::from_yaml_str(&text, path)
    }

    /// The YAML text of the camera file (rectification identity, projection `[K | 0]`).
    pub fn to_yaml_string(&self) -> String {
        let c = &self.camera;
        let d = c.distortion.to_array();
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let name = if self.camera_name.is_empty() {
            "camera".to_string()
        } else {
            self.camera_name.clone()
        };
        format!(
            "image_width: {w}\nimage_height: {h}\ncamera_name: {name:?}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{k}]\n\
             distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{d}]\n\
             rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n\
             projection_matrix:\n  rows: 3\n  cols: 4\n  data: [{p}]\n",
            w = c.width_px,
            h = c.height_px,
            k = list(&[c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0]),
            d = list(&d),
            p = list(&[c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0]),
        )
    }

    /// Write the camera file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.to_yaml_string()).map_err(|source| CalibError::CameraFileWrite {
            path: PathBuf::from(path),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROS_FILE: &str = "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [430.215550, 0.000000, 306.691343, 0.000000, 430.531693, 227.224800, 0.000000, 0.000000, 1.000000]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.337586, 0.111612, -0.000218, -0.000030, 0.0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: [295.5, 0, 285.5, 0, 0, 375.1, 222.3, 0, 0, 0, 1, 0]\n";

    #[test]
    fn reads_a_ros_file() {
        let info = CameraInfo::from_yaml_str(ROS_FILE, Path::new("x.yaml")).unwrap();
        assert_eq!(info.camera_name, "narrow_stereo");
        assert_eq!(info.camera.width_px, 640);
        assert_eq!(info.camera.fx_px, 430.215550);
        assert_eq!(info.camera.cy_px, 227.224800);
        assert_eq!(info.camera.distortion.k1, -0.337586);
        assert_eq!(info.camera.distortion.p2, -0.000030);
    }

    #[test]
    fn write_read_round_trip() {
        let info = CameraInfo::from_yaml_str(ROS_FILE, Path::new("x.yaml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cam.yaml");
        info.save(&p).unwrap();
        let back = CameraInfo::load(&p).unwrap();
        assert_eq!(back, info);
    }

    #[test]
    fn errors_name_field_and_file() {
        let cases = [
            (ROS_FILE.replace("image_width: 640\n", ""), "image_width"),
            (
                ROS_FILE.replace("image_height: 480", "image_height: -3"),
                "image_height",
            ),
            (
                ROS_FILE.replace("0.000000, 0.000000, 1.000000]", "0.000000, 1.000000]"),
                "camera_matrix.data",
            ),
            (ROS_FILE.replace("306.691343", "abc"), "camera_matrix.data"),
            (ROS_FILE.replace("plumb_bob", "fisheye"), "distortion_model"),
            (
                ROS_FILE.replace("  cols: 5", "  cols: 4"),
                "distortion_coefficients.cols",
            ),
            (ROS_FILE.replace("430.215550", "0.0"), "camera_matrix"),
            ("[1, 2]".to_string(), "<document>"),
            ("a: [".to_string(), "<document>"),
        ];
        for (text, field) in cases {
            let err = CameraInfo::from_yaml_str(&text, Path::new("bad.yaml"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("bad.yaml") && err.contains(&format!("`{field}`")),
                "{err}"
            );
            assert!(!err.contains('\n'), "multi-line error: {err}");
        }
        let missing = CameraInfo::load("/nonexistent/cam.yaml")
            .unwrap_err()
            .to_string();
        assert!(missing.contains("/nonexistent/cam.yaml"), "{missing}");
    }
}
