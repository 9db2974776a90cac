//! `vservo cameras [--json]`: the cameras both live backends find (Aravis GenICam devices and
//! V4L2 devices for OpenCV), with the spec that opens each.

use vservo_datasets::live::DeviceInfo;

/// A table, one camera a line, with a header; a line saying so when nothing is found.
pub fn format_cameras(list: &[DeviceInfo]) -> String {
    if list.is_empty() {
        return "no camera found (aravis: GigE Vision / USB3 Vision; opencv: /sys/class/video4linux)\n"
            .into();
    }
    let rows: Vec<[String; 6]> = list
        .iter()
        .map(|d| {
            [
                d.spec(),
                d.vendor.clone(),
                d.model.clone(),
                d.serial.clone(),
                d.address.clone(),
                d.protocol.clone(),
            ]
        })
        .collect();
    let header = ["spec", "vendor", "model", "serial", "address", "protocol"];
    let mut widths = header.map(str::len);
    for r in &rows {
        for (w, c) in widths.iter_mut().zip(r) {
            *w = (*w).max(c.len());
        }
    }
    let line = |cells: &[&str]| {
        let mut s = cells
            .iter()
            .zip(widths)
            .map(|(c, w)| format!("{c:<w$}"))
            .collect::<Vec<_>>()
            .join("  ");
        s.truncate(s.trim_end().len());
        s.push('\n');
        s
    };
    let mut out = line(&header);
    for r in &rows {
        out += &line(&r.iter().map(String::as_str).collect::<Vec<_>>());
    }
    out
}

/// The list as JSON: `{"cameras": [{backend, id, spec, vendor, model, serial, address,
/// protocol}]}`.
pub fn cameras_json(list: &[DeviceInfo]) -> serde_json::Value {
    let cams: Vec<serde_json::Value> = list
        .iter()
        .map(|d| {
            let mut v = serde_json::to_value(d).unwrap_or_default();
            v["spec"] = d.spec().into();
            v
        })
        .collect();
    serde_json::json!({ "cameras": cams })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_and_json() {
        let d = DeviceInfo {
            backend: "aravis".into(),
            id: "Aravis-Fake-GV01".into(),
            vendor: "Aravis".into(),
            model: "Fake".into(),
            serial: "GV01".into(),
            address: "127.0.0.1".into(),
            protocol: "GigEVision".into(),
        };
        let t = format_cameras(std::slice::from_ref(&d));
        let lines: Vec<&str> = t.lines().collect();
        assert!(lines[0].starts_with("spec"));
        assert!(
            lines[1].starts_with("aravis:Aravis-Fake-GV01  Aravis"),
            "{t}"
        );
        let j = cameras_json(&[d]);
        assert_eq!(j["cameras"][0]["spec"], "aravis:Aravis-Fake-GV01");
        assert_eq!(j["cameras"][0]["serial"], "GV01");
        assert!(format_cameras(&[]).starts_with("no camera found"));
    }
}
