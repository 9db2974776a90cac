//! The RSI XML telegrams (Ethernet RSI over UDP), as described in
//! `docs/protocols.md` (part KUKA RSI) of the repository.
//!
//! Controller → PC, root `<Rob Type="KUKA">` (RSI §3 of `docs/protocols.md`; children in the order of
//! the `SEND` list of the controller's Ethernet config, `IPOC` last):
//!
//! | element | form | used here as |
//! |---|---|---|
//! | `RIst` | attributes `X Y Z A B C` | actual tool pose, mm / deg (logged, not needed by the loop) |
//! | `RSol` | attributes `X Y Z A B C` | setpoint tool pose, mm / deg |
//! | `AIPos` | attributes `A1`…`A6` | actual axis positions, deg: the measured joints 1-6 |
//! | `ASPos` | attributes `A1`…`A6` | setpoint axis positions, deg |
//! | `EIPos` | attributes `E1`…`E6` | actual external axes, deg: the measured joints 7-12 |
//! | `Delay` | attribute `D` | the controller's count of late replies (§5) |
//! | `IPOC` | text, unsigned integer | cycle stamp, echoed verbatim (§3: ms clock on a real KR C4) |
//!
//! The root's type attribute is accepted as `Type` or `TYPE` (§3: the real captures write
//! `Type`, the kuka_experimental simulator `TYPE`), whitespace and attribute order do not matter
//! (a real XML parser, `roxmltree`, not fixed offsets), and a first datagram without `AIPos`
//! (RSI ≤ 2.3 sends a nearly empty one, §3) is reported as [`RobTelegram::aipos`] `None`.
//!
//! PC → controller, root `<Sen Type="...">` (§4): the axis corrections element (attributes
//! `A1`…`A6`, deg), the external-axis corrections element (attributes `E1`…`E6`, deg), an
//! optional stop element (text `0`/`1`) and the echoed `IPOC`. The element names are channel
//! names of the controller's config, not keywords (§4): they are [`RsiTags`], default `AKorr`,
//! `EKorr` and `Stop`, `Sen Type="ImFree"`. Values are written with 6 decimals (as ROS 1 and
//! kroshu do, §4) and never as NaN or infinity: [`format_sen`] refuses them.
//!
//! Joint mapping of a chain with `n` joints: joints 1-6 are the axes `A1`…`A6`, joints 7-12 the
//! external axes `E1`…`E6`. For a 7-DOF SDA5F arm that is S L E U R B → A1…A6 and T → E1 (one
//! RSI channel per arm); all joints are rotary, so every value is in degrees.

use serde::{Deserialize, Serialize};

use crate::error::{ControlError, Result};

/// Channel names and the sensor type of the reply (must match the controller's config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RsiTags {
    /// `Sen Type` (the config's `SENTYPE`).
    pub sen_type: String,
    /// Element of the axis corrections (attributes `A1`…`A6`).
    pub axis: String,
    /// Element of the external-axis corrections (attributes `E1`…`E6`).
    pub ext: String,
    /// Element that ends RSI motion with text `1`, if the config has one.
    pub stop: Option<String>,
}

impl Default for RsiTags {
    fn default() -> Self {
        Self {
            sen_type: "ImFree".into(),
            axis: "AKorr".into(),
            ext: "EKorr".into(),
            stop: Some("Stop".into()),
        }
    }
}

/// One controller telegram.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobTelegram {
    /// Actual tool pose X, Y, Z (mm), A, B, C (deg).
    pub rist: Option<[f64; 6]>,
    /// Setpoint tool pose.
    pub rsol: Option<[f64; 6]>,
    /// Actual axis positions A1…A6, deg.
    pub aipos: Option<[f64; 6]>,
    /// Setpoint axis positions A1…A6, deg.
    pub aspos: Option<[f64; 6]>,
    /// Actual external axes E1…E6, deg.
    pub eipos: Option<[f64; 6]>,
    /// Late-reply counter `Delay D`.
    pub delay: Option<u64>,
    /// Cycle stamp to echo.
    pub ipoc: u64,
}

/// One reply.
#[derive(Debug, Clone, PartialEq)]
pub struct SenReply {
    /// Axis corrections A1…A6, deg.
    pub axis_deg: [f64; 6],
    /// External-axis corrections E1…E6, deg (`None`: element not sent).
    pub ext_deg: Option<[f64; 6]>,
    /// Ends RSI motion.
    pub stop: bool,
    /// The IPOC of the telegram answered.
    pub ipoc: u64,
}

const POSE: [&str; 6] = ["X", "Y", "Z", "A", "B", "C"];
const AXES: [&str; 6] = ["A1", "A2", "A3", "A4", "A5", "A6"];
const EXT: [&str; 6] = ["E1", "E2", "E3", "E4", "E5", "E6"];

fn protocol(what: &str, problem: impl Into<String>) -> ControlError {
    ControlError::Protocol {
        what: what.into(),
        problem: problem.into(),
    }
}

fn attrs6(node: roxmltree::Node<'_, '_>, names: [&str; 6], what: &str) -> Result<[f64; 6]> {
    let mut out = [0.0; 6];
    for (k, name) in names.iter().enumerate() {
        let text = node.attribute(*name).ok_or_else(|| {
            protocol(
                what,
                format!("<{}> has no attribute {name}", node.tag_name().name()),
            )
        })?;
        out[k] = text.trim().parse::<f64>().map_err(|_| {
            protocol(
                what,
                format!(
                    "<{} {name}=\"{text}\"> is not a number",
                    node.tag_name().name()
                ),
            )
        })?;
    }
    Ok(out)
}

/// Parses a controller telegram (`<Rob>`). Fails on bad XML, another root, a missing or
/// non-integer `IPOC`, or a known element with a missing or non-numeric attribute.
pub fn parse_rob(text: &str) -> Result<RobTelegram> {
    const WHAT: &str = "RSI telegram";
    let doc = roxmltree::Document::parse(text).map_err(|e| protocol(WHAT, e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "Rob" {
        return Err(protocol(
            WHAT,
            format!("root element <{}> instead of <Rob>", root.tag_name().name()),
        ));
    }
    let mut t = RobTelegram::default();
    let mut ipoc = None;
    for child in root.children().filter(|n| n.is_element()) {
        match child.tag_name().name() {
            "RIst" => t.rist = Some(attrs6(child, POSE, WHAT)?),
            "RSol" => t.rsol = Some(attrs6(child, POSE, WHAT)?),
            "AIPos" => t.aipos = Some(attrs6(child, AXES, WHAT)?),
            "ASPos" => t.aspos = Some(attrs6(child, AXES, WHAT)?),
            "EIPos" => t.eipos = Some(attrs6(child, EXT, WHAT)?),
            "Delay" => {
                let d = child
                    .attribute("D")
                    .ok_or_else(|| protocol(WHAT, "<Delay> has no attribute D"))?;
                t.delay =
                    Some(d.trim().parse().map_err(|_| {
                        protocol(WHAT, format!("<Delay D=\"{d}\"> is not a count"))
                    })?);
            }
            "IPOC" => {
                let s = child.text().unwrap_or("").trim();
                ipoc = Some(
                    s.parse::<u64>()
                        .map_err(|_| protocol(WHAT, format!("<IPOC>{s}</IPOC> is not a count")))?,
                );
            }
            _ => {} // user channels (Digout, Tech, ...) are not used
        }
    }
    t.ipoc = ipoc.ok_or_else(|| protocol(WHAT, "no <IPOC>"))?;
    Ok(t)
}

fn push_attrs(s: &mut String, tag: &str, names: [&str; 6], v: &[f64; 6], decimals: usize) {
    s.push('<');
    s.push_str(tag);
    for (n, x) in names.iter().zip(v) {
        s.push_str(&format!(" {n}=\"{x:.decimals$}\""));
    }
    s.push_str("/>");
}

/// Writes a controller telegram as a KR C4 does (fake controllers): `Type="KUKA"`, elements in
/// the kuka_experimental SEND order `RIst RSol AIPos ASPos EIPos Delay`, `IPOC` last, values with
/// `decimals` places (the context's `Precision`), a single line feed at the end.
pub fn format_rob(t: &RobTelegram, decimals: usize) -> String {
    let mut s = String::from("<Rob Type=\"KUKA\">");
    if let Some(v) = &t.rist {
        push_attrs(&mut s, "RIst", POSE, v, decimals);
    }
    if let Some(v) = &t.rsol {
        push_attrs(&mut s, "RSol", POSE, v, decimals);
    }
    if let Some(v) = &t.aipos {
        push_attrs(&mut s, "AIPos", AXES, v, decimals);
    }
    if let Some(v) = &t.aspos {
        push_attrs(&mut s, "ASPos", AXES, v, decimals);
    }
    if let Some(v) = &t.eipos {
        push_attrs(&mut s, "EIPos", EXT, v, decimals);
    }
    if let Some(d) = t.delay {
        s.push_str(&format!("<Delay D=\"{d}\"/>"));
    }
    s.push_str(&format!("<IPOC>{}</IPOC></Rob>\n", t.ipoc));
    s
}

/// Writes a reply. Refuses (error) any non-finite value: nothing NaN or infinite goes on the
/// wire.
pub fn format_sen(r: &SenReply, tags: &RsiTags) -> Result<String> {
    let all = r.axis_deg.iter().chain(r.ext_deg.iter().flatten());
    if let Some(x) = all.clone().find(|x| !x.is_finite()) {
        return Err(ControlError::NonFinite {
            what: format!("RSI reply correction {x}"),
        });
    }
    let mut s = format!("<Sen Type=\"{}\">", tags.sen_type);
    if let (Some(tag), true) = (&tags.stop, r.stop) {
        s.push_str(&format!("<{tag}>1</{tag}>"));
    }
    push_attrs(&mut s, &tags.axis, AXES, &r.axis_deg, 6);
    if let Some(e) = &r.ext_deg {
        push_attrs(&mut s, &tags.ext, EXT, e, 6);
    }
    s.push_str(&format!("<IPOC>{}</IPOC></Sen>", r.ipoc));
    Ok(s)
}

/// Parses a reply (fake controllers). Missing correction elements read as `None`/zero like
/// HOLDON would not; numbers are parsed as written, so a `NaN` or `inf` sent by a faulty client
/// shows up as such (for the fake to flag it).
pub fn parse_sen(text: &str, tags: &RsiTags) -> Result<SenReply> {
    const WHAT: &str = "RSI reply";
    let doc = roxmltree::Document::parse(text).map_err(|e| protocol(WHAT, e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "Sen" {
        return Err(protocol(
            WHAT,
            format!("root element <{}> instead of <Sen>", root.tag_name().name()),
        ));
    }
    let mut axis = None;
    let mut ext = None;
    let mut stop = false;
    let mut ipoc = None;
    for child in root.children().filter(|n| n.is_element()) {
        let name = child.tag_name().name();
        if name == tags.axis {
            axis = Some(attrs6(child, AXES, WHAT)?);
        } else if name == tags.ext {
            ext = Some(attrs6(child, EXT, WHAT)?);
        } else if tags.stop.as_deref() == Some(name) {
            stop = child.text().map(str::trim) == Some("1");
        } else if name == "IPOC" {
            let s = child.text().unwrap_or("").trim();
            ipoc = Some(
                s.parse::<u64>()
                    .map_err(|_| protocol(WHAT, format!("<IPOC>{s}</IPOC> is not a count")))?,
            );
        }
    }
    Ok(SenReply {
        axis_deg: axis.ok_or_else(|| protocol(WHAT, format!("no <{}>", tags.axis)))?,
        ext_deg: ext,
        stop,
        ipoc: ipoc.ok_or_else(|| protocol(WHAT, "no <IPOC>"))?,
    })
}

/// Joint values (any unit) of an `n`-joint chain from axis and external-axis values (see the
/// module doc for the mapping). Fails when `n > 12` or joints 7… are needed but `ext` is missing.
pub fn joints_from_axes(axes: &[f64; 6], ext: Option<&[f64; 6]>, n: usize) -> Result<Vec<f64>> {
    if n > 12 {
        return Err(ControlError::InvalidInput {
            what: "RSI joint mapping".into(),
            problem: format!("{n} joints, at most 12 (A1-A6, E1-E6)"),
        });
    }
    let mut out: Vec<f64> = axes.iter().take(n.min(6)).copied().collect();
    if n > 6 {
        let e =
            ext.ok_or_else(|| protocol("RSI telegram", format!("no <EIPos> for {n} joints")))?;
        out.extend(e.iter().take(n - 6));
    }
    Ok(out)
}

/// Axis and external-axis values from joint values (inverse of [`joints_from_axes`]; unused
/// entries zero). `ext` is `None` for chains of at most 6 joints.
pub fn axes_from_joints(q: &[f64]) -> ([f64; 6], Option<[f64; 6]>) {
    let mut a = [0.0; 6];
    for (k, x) in q.iter().take(6).enumerate() {
        a[k] = *x;
    }
    if q.len() > 6 {
        let mut e = [0.0; 6];
        for (k, x) in q.iter().skip(6).take(6).enumerate() {
            e[k] = *x;
        }
        (a, Some(e))
    } else {
        (a, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The example exchange of RSI §8 of `docs/protocols.md`.
    const ROB: &str = r#"<Rob Type="KUKA"><RIst X="1702.4185" Y="37.1460" Z="1630.9027" A="1.2500" B="44.6500" C="0.0000"/><RSol X="1702.4190" Y="37.1455" Z="1630.9031" A="1.2500" B="44.6500" C="0.0000"/><AIPos A1="1.2498" A2="-89.5003" A3="90.2501" A4="0.0000" A5="45.0999" A6="0.0001"/><ASPos A1="0.0000" A2="-90.0000" A3="90.0000" A4="0.0000" A5="45.0000" A6="0.0000"/><Delay D="0"/><IPOC>2794140</IPOC></Rob>
"#;

    #[test]
    fn parses_the_example_telegram() {
        let t = parse_rob(ROB).unwrap();
        assert_eq!(t.ipoc, 2794140);
        assert_eq!(
            t.aipos.unwrap(),
            [1.2498, -89.5003, 90.2501, 0.0, 45.0999, 0.0001]
        );
        assert_eq!(t.aspos.unwrap()[1], -90.0);
        assert_eq!(t.rist.unwrap()[0], 1702.4185);
        assert_eq!(t.delay, Some(0));
        assert_eq!(t.eipos, None);
        // format_rob reproduces it byte for byte (387 bytes, §8)
        assert_eq!(format_rob(&t, 4), ROB);
        assert_eq!(ROB.trim_end().len(), 387);
    }

    #[test]
    fn accepts_variants_of_a_real_controller() {
        // TYPE instead of Type, a doubled space, newlines, another attribute order, extra user
        // channels, an EIPos.
        let text = "<Rob TYPE=\"KUKA\">\n <AIPos A6=\"6\"  A1=\"1\" A2=\"2\" A3=\"3\" A4=\"4\" A5=\"5\"/>\n<Digout o1=\"0\"/><EIPos E1=\"7.5\" E2=\"0\" E3=\"0\" E4=\"0\" E5=\"0\" E6=\"0\"/><IPOC> 42 </IPOC></Rob>";
        let t = parse_rob(text).unwrap();
        assert_eq!(t.aipos.unwrap(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(t.ipoc, 42);
        let q = joints_from_axes(&t.aipos.unwrap(), t.eipos.as_ref(), 7).unwrap();
        assert_eq!(q, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.5]);
        // the nearly empty first frame of RSI <= 2.3
        let t = parse_rob("<Rob Type=\"KUKA\"><IPOC>0</IPOC></Rob>").unwrap();
        assert!(t.aipos.is_none());
    }

    #[test]
    fn malformed_telegrams_are_one_line_errors() {
        for (text, needle) in [
            ("<Rob Type=\"KUKA\"><AIPos A1=\"1\"/><IPOC>1</IPOC></Rob>", "no attribute A2"),
            ("<Rob><IPOC>x</IPOC></Rob>", "not a count"),
            ("<Rob><AIPos A1=\"a\" A2=\"0\" A3=\"0\" A4=\"0\" A5=\"0\" A6=\"0\"/><IPOC>1</IPOC></Rob>", "not a number"),
            ("<Rob Type=\"KUKA\"></Rob>", "no <IPOC>"),
            ("<Sen><IPOC>1</IPOC></Sen>", "instead of <Rob>"),
            ("<Rob><IPOC>1</IPOC>", "RSI telegram"),
            ("\u{0}\u{1}garbage", "RSI telegram"),
        ] {
            let e = parse_rob(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn reply_round_trip_and_no_non_finite_on_the_wire() {
        let tags = RsiTags::default();
        let r = SenReply {
            axis_deg: [1.26, 0.505, 0.2525, 0.0, 0.101, -0.000001],
            ext_deg: Some([2.5, 0.0, 0.0, 0.0, 0.0, 0.0]),
            stop: false,
            ipoc: 2794140,
        };
        let s = format_sen(&r, &tags).unwrap();
        assert!(s.starts_with("<Sen Type=\"ImFree\"><AKorr A1=\"1.260000\" A2=\"0.505000\""));
        assert!(s.ends_with("<IPOC>2794140</IPOC></Sen>"));
        assert!(s.len() < 1024);
        assert_eq!(parse_sen(&s, &tags).unwrap(), r);
        let stop = SenReply {
            stop: true,
            ext_deg: None,
            ..r.clone()
        };
        let s = format_sen(&stop, &tags).unwrap();
        assert!(s.contains("<Stop>1</Stop>"));
        assert_eq!(parse_sen(&s, &tags).unwrap(), stop);
        for bad in [f64::NAN, f64::INFINITY] {
            let mut b = r.clone();
            b.axis_deg[3] = bad;
            assert!(format_sen(&b, &tags).is_err());
            let mut b = r.clone();
            b.ext_deg = Some([bad; 6]);
            assert!(format_sen(&b, &tags).is_err());
        }
        // the kuka_experimental layout (AK) parses with its tags
        let ak = RsiTags {
            axis: "AK".into(),
            ..RsiTags::default()
        };
        let s = "<Sen Type=\"ImFree\"><AK A1=\"1.260000\" A2=\"0.505000\" A3=\"0.252500\" A4=\"0.000000\" A5=\"0.101000\" A6=\"0.000000\"/><IPOC>2794140</IPOC></Sen>";
        assert_eq!(s.len(), 134); // §8
        assert_eq!(parse_sen(s, &ak).unwrap().axis_deg[0], 1.26);
        assert!(parse_sen(s, &tags).is_err());
    }

    #[test]
    fn joint_mapping() {
        let q: Vec<f64> = (1..=7).map(f64::from).collect();
        let (a, e) = axes_from_joints(&q);
        assert_eq!(joints_from_axes(&a, e.as_ref(), 7).unwrap(), q);
        let (a, e) = axes_from_joints(&q[..6]);
        assert!(e.is_none());
        assert_eq!(joints_from_axes(&a, None, 6).unwrap(), q[..6].to_vec());
        assert!(joints_from_axes(&a, None, 7).is_err());
        assert!(joints_from_axes(&a, None, 13).is_err());
    }
}
