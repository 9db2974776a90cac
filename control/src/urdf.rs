//! URDF robot descriptions → [`SerialChain`].
//!
//! [`chain_from_urdf`] reads the `<link>` and `<joint>` children of a URDF `<robot>` and builds the
//! serial chain from `base_link` to `tip_link`; [`load_urdf_chain`] does the same for a file.
//! The XML is parsed with `roxmltree` (already the RSI telegram parser of this crate; read-only
//! DOM, no DTD, no I/O); only the kinematic elements are read.
//!
//! # Conventions (those of URDF, and of [`SerialChain`])
//!
//! * `<origin xyz="x y z" rpy="r p y"/>` places the joint frame in its parent link: metres, and
//!   radians with fixed-axis roll-pitch-yaw R = Rz(yaw)·Ry(pitch)·Rx(roll) ([`rpy_isometry`]).
//!   A missing `<origin>`, `xyz` or `rpy` is zero.
//! * `<axis xyz="..."/>` is given in the joint frame; it defaults to `1 0 0` and is normalised.
//!   A zero axis is an error.
//! * **Fixed joints** fold into the origin of the next movable joint of the chain; the fixed
//!   joints after the last movable one become [`SerialChain::last_from_tool`] (so the chain's
//!   tool frame is `tip_link`). A chain of fixed joints only has no joints and
//!   `last_from_tool = base_from_tip`.
//! * **revolute**: `<limit>` is required (as in the URDF spec and urdfdom); `lower`/`upper`
//!   default to 0 (spec), `velocity` is required (spec), `effort` is ignored.
//! * **continuous**: no position limits, stored as `lower_rad = -∞`, `upper_rad = +∞`
//!   ([`SerialChain::check_limits`] and [`SerialChain::clamp_to_limits`] then never bind);
//!   `<limit>` is optional and its `lower`/`upper` are ignored; without a `velocity` the velocity
//!   limit is `+∞` (the file states none). Consumers that need finite limits reject such a
//!   joint with an error naming it instead of running unbounded: `SafetyLayer::new` does, and
//!   `joint_limit_cost` rejects non-finite limits. Give the joint limits before using it there.
//! * **prismatic, floating and planar joints are rejected** when they lie on the chain
//!   (a one-line error naming the joint): [`Joint`] is a revolute joint whose limits are in
//!   radians. They are allowed elsewhere in the tree (e.g. a gripper finger beside the chain).
//! * Ignored: `visual`, `collision`, `inertial`, `mimic`, `calibration`, `dynamics`,
//!   `safety_controller`, `transmission`, `gazebo`, `material`, meshes (`package://`), and any
//!   element that is not a direct `<link>` or `<joint>` child of `<robot>`. A `mimic` joint is
//!   read as an ordinary joint.
//!
//! # Errors
//!
//! One line each ([`ControlError::Urdf`], naming the input, the element and the problem; names
//! and numbers from the file are quoted): not XML; a root element other than `<robot>`; a
//! `<link>` or `<joint>` without a name, duplicate names; a joint without `type`, `<parent link>`
//! or `<child link>`, or naming a link that is not declared; an unknown joint type; a bad
//! number in `xyz`, `rpy`, `axis` or `limit` (not a finite number, wrong count, `lower > upper`,
//! negative velocity); a zero axis; a link with two parent joints; a loop; an unknown
//! `base_link` or `tip_link` (with the known links listed, truncated); no chain from base to
//! tip. These checks cover the whole file, except the rejected joint types, which only matter
//! on the chain. File read errors are [`ControlError::Io`] naming the file.
//!
//! ```
//! use nalgebra::DVector;
//! use vservo_control::chain_from_urdf;
//!
//! let urdf = r#"<robot name="arm">
//!   <link name="base"/> <link name="l1"/> <link name="tool"/>
//!   <joint name="j1" type="revolute">
//!     <parent link="base"/> <child link="l1"/>
//!     <origin xyz="0 0 0.5"/> <axis xyz="0 0 1"/>
//!     <limit lower="-1.5" upper="1.5" velocity="2"/>
//!   </joint>
//!   <joint name="tool_joint" type="fixed">
//!     <parent link="l1"/> <child link="tool"/> <origin xyz="0.3 0 0"/>
//!   </joint>
//! </robot>"#;
//! let chain = chain_from_urdf(urdf, "base", "tool")?;
//! assert_eq!(chain.dof(), 1);
//! let base_from_tool = chain.forward(&DVector::from_element(1, std::f64::consts::FRAC_PI_2))?;
//! assert!((base_from_tool.translation.vector - nalgebra::Vector3::new(0.0, 0.3, 0.5)).norm() < 1e-12);
//! assert!(chain_from_urdf(urdf, "base", "l2").is_err()); // unknown link
//! # Ok::<(), vservo_control::ControlError>(())
//! ```

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Unit, Vector3};
use roxmltree::{Document, Node};

use crate::error::{ControlError, Result};
use crate::kinematics::{rpy_isometry, Joint, SerialChain};

/// How many link names an "unknown link" error lists before "… and N more".
const LISTED_LINKS: usize = 8;

/// The serial chain from `base_link` to `tip_link` of a URDF document (see the module doc for
/// the conventions and errors). The chain is named `"<robot>:<base_link>-><tip_link>"`; its
/// joints are the movable joints of the path in order from the base, with their URDF names.
pub fn chain_from_urdf(xml: &str, base_link: &str, tip_link: &str) -> Result<SerialChain> {
    parse_chain("URDF", xml, base_link, tip_link)
}

/// [`chain_from_urdf`] of the file at `path`; every error names the file.
pub fn load_urdf_chain(path: &Path, base_link: &str, tip_link: &str) -> Result<SerialChain> {
    let xml = std::fs::read_to_string(path).map_err(|e| ControlError::Io {
        what: format!("read URDF file {:?}", path.display().to_string()),
        problem: one_line(&e.to_string()),
    })?;
    parse_chain(
        &format!("URDF file {:?}", path.display().to_string()),
        &xml,
        base_link,
        tip_link,
    )
}

/// The joint types of URDF.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Floating,
    Planar,
}

/// One `<joint>` as read from the file.
struct UrdfJoint<'a> {
    name: &'a str,
    kind: Kind,
    parent: &'a str,
    child: &'a str,
    parent_from_joint: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    lower: f64,
    upper: f64,
    velocity: f64,
}

/// Builds the error of document `what`.
fn urdf_error(what: &str, problem: String) -> ControlError {
    ControlError::Urdf {
        what: what.to_string(),
        problem,
    }
}

/// `s` with line breaks replaced, so an error stays on one line.
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

fn parse_chain(what: &str, xml: &str, base_link: &str, tip_link: &str) -> Result<SerialChain> {
    let err = |problem: String| urdf_error(what, problem);
    let doc =
        Document::parse(xml).map_err(|e| err(format!("not XML: {}", one_line(&e.to_string()))))?;
    let robot = doc.root_element();
    if robot.tag_name().name() != "robot" {
        return Err(err(format!(
            "no <robot> root element (found <{}>)",
            robot.tag_name().name()
        )));
    }
    let robot_name = robot.attribute("name").unwrap_or("robot");
    let line = |node: Node| doc.text_pos_at(node.range().start).row;

    // links
    let mut links: Vec<&str> = Vec::new();
    let mut link_index: HashMap<&str, usize> = HashMap::new();
    for node in elements(robot, "link") {
        let name = node.attribute("name").ok_or_else(|| {
            err(format!(
                "<link> at line {} has no name attribute",
                line(node)
            ))
        })?;
        if link_index.insert(name, links.len()).is_some() {
            return Err(err(format!("link {name:?} is declared twice")));
        }
        links.push(name);
    }

    // joints
    let mut joints: Vec<UrdfJoint> = Vec::new();
    let mut joint_names: HashSet<&str> = HashSet::new();
    for node in elements(robot, "joint") {
        let joint = parse_joint(node, line(node)).map_err(&err)?;
        if !joint_names.insert(joint.name) {
            return Err(err(format!("joint {:?} is declared twice", joint.name)));
        }
        joints.push(joint);
    }

    // the tree: the parent joint of every link
    let mut parent_joint: Vec<Option<usize>> = vec![None; links.len()];
    for (j, joint) in joints.iter().enumerate() {
        let known = |role: &str, link: &str| {
            link_index.get(link).copied().ok_or_else(|| {
                err(format!(
                    "joint {:?}: {role} link {link:?} is not a declared <link>",
                    joint.name
                ))
            })
        };
        known("parent", joint.parent)?;
        let child = known("child", joint.child)?;
        if let Some(other) = parent_joint[child] {
            return Err(err(format!(
                "link {:?} has two parent joints, {:?} and {:?}",
                joint.child, joints[other].name, joint.name
            )));
        }
        parent_joint[child] = Some(j);
    }
    let parent_link = |link: usize| parent_joint[link].map(|j| link_index[joints[j].parent]);
    check_no_loop(&links, &parent_link).map_err(&err)?;

    let find = |role: &str, name: &str| {
        link_index
            .get(name)
            .copied()
            .ok_or_else(|| err(format!("unknown {role} {name:?} ({})", list_links(&links))))
    };
    let base = find("base_link", base_link)?;
    let tip = find("tip_link", tip_link)?;

    // walk up from the tip to the base (the tree has no loop, so this ends)
    let mut path = Vec::new();
    let mut link = tip;
    while link != base {
        match parent_joint[link] {
            Some(j) => {
                path.push(j);
                link = link_index[joints[j].parent];
            }
            None => {
                return Err(err(format!(
                    "no chain from base_link {base_link:?} to tip_link {tip_link:?}: \
                     {tip_link:?} is not below {base_link:?} (its root link is {:?})",
                    links[link]
                )))
            }
        }
    }
    path.reverse();

    let mut chain_joints = Vec::new();
    let mut pending = Isometry3::identity();
    for &j in &path {
        let joint = &joints[j];
        match joint.kind {
            Kind::Fixed => pending *= joint.parent_from_joint,
            Kind::Revolute | Kind::Continuous => {
                chain_joints.push(Joint {
                    name: joint.name.to_string(),
                    parent_from_joint: pending * joint.parent_from_joint,
                    axis: joint.axis,
                    lower_rad: joint.lower,
                    upper_rad: joint.upper,
                    max_velocity_rad_s: joint.velocity,
                });
                pending = Isometry3::identity();
            }
            Kind::Prismatic | Kind::Floating | Kind::Planar => {
                return Err(err(format!(
                    "joint {:?} on the chain from {base_link:?} to {tip_link:?} is {}: only \
                     revolute, continuous and fixed joints are supported",
                    joint.name,
                    kind_name(joint.kind)
                )))
            }
        }
    }
    Ok(SerialChain {
        name: format!("{robot_name}:{base_link}->{tip_link}"),
        joints: chain_joints,
        last_from_tool: pending,
    })
}

/// The direct element children of `node` named `name` (local name, any namespace).
fn elements<'a, 'input: 'a>(
    node: Node<'a, 'input>,
    name: &'a str,
) -> impl Iterator<Item = Node<'a, 'input>> + 'a {
    node.children()
        .filter(move |c| c.is_element() && c.tag_name().name() == name)
}

/// The first element child of `node` named `name`.
fn child<'a, 'input>(node: Node<'a, 'input>, name: &str) -> Option<Node<'a, 'input>> {
    node.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

fn kind_name(kind: Kind) -> &'static str {
    match kind {
        Kind::Revolute => "revolute",
        Kind::Continuous => "continuous",
        Kind::Prismatic => "prismatic",
        Kind::Fixed => "fixed",
        Kind::Floating => "floating",
        Kind::Planar => "planar",
    }
}

/// The known links for an error message: the first [`LISTED_LINKS`] names, then a count.
fn list_links(links: &[&str]) -> String {
    if links.is_empty() {
        return "the file declares no links".into();
    }
    let listed: Vec<String> = links
        .iter()
        .take(LISTED_LINKS)
        .map(|l| format!("{l:?}"))
        .collect();
    let more = links.len().saturating_sub(LISTED_LINKS);
    if more > 0 {
        format!("links: {} and {more} more", listed.join(", "))
    } else {
        format!("links: {}", listed.join(", "))
    }
}

/// Fails when following parent joints from some link comes back to it.
fn check_no_loop(
    links: &[&str],
    parent_link: &dyn Fn(usize) -> Option<usize>,
) -> std::result::Result<(), String> {
    // 0: not seen, 1: on the current walk, 2: known to reach a root
    let mut state = vec![0u8; links.len()];
    for start in 0..links.len() {
        let mut walk = Vec::new();
        let mut link = Some(start);
        while let Some(l) = link {
            match state[l] {
                2 => break,
                1 => {
                    return Err(format!(
                        "the joints form a loop through link {:?}",
                        links[l]
                    ))
                }
                _ => {
                    state[l] = 1;
                    walk.push(l);
                    link = parent_link(l);
                }
            }
        }
        for l in walk {
            state[l] = 2;
        }
    }
    Ok(())
}

/// Reads one `<joint>` (the element at `line`); the error names the joint.
fn parse_joint<'a>(node: Node<'a, '_>, line: u32) -> std::result::Result<UrdfJoint<'a>, String> {
    let name = node
        .attribute("name")
        .ok_or_else(|| format!("<joint> at line {line} has no name attribute"))?;
    let fail = |problem: String| format!("joint {name:?}: {problem}");
    let kind = match node.attribute("type") {
        None => return Err(fail("no type attribute".into())),
        Some("revolute") => Kind::Revolute,
        Some("continuous") => Kind::Continuous,
        Some("prismatic") => Kind::Prismatic,
        Some("fixed") => Kind::Fixed,
        Some("floating") => Kind::Floating,
        Some("planar") => Kind::Planar,
        Some(other) => {
            return Err(fail(format!(
                "unknown joint type {other:?} (expected revolute, continuous, prismatic, fixed, \
                 floating or planar)"
            )))
        }
    };
    let link_of = |element: &str| {
        child(node, element)
            .ok_or_else(|| fail(format!("no <{element}> element")))?
            .attribute("link")
            .ok_or_else(|| fail(format!("<{element}> has no link attribute")))
    };
    let parent = link_of("parent")?;
    let child_link = link_of("child")?;

    let origin = child(node, "origin");
    let vec3 =
        |element: Option<Node>, element_name: &str, attr: &str, default: [f64; 3]| match element
            .and_then(|e| e.attribute(attr))
        {
            None => Ok(default),
            Some(text) => {
                numbers::<3>(text).map_err(|p| fail(format!("{element_name} {attr} {p}")))
            }
        };
    let xyz = vec3(origin, "origin", "xyz", [0.0; 3])?;
    let rpy = vec3(origin, "origin", "rpy", [0.0; 3])?;

    let mut axis = Vector3::x_axis();
    if kind != Kind::Fixed {
        let a = vec3(child(node, "axis"), "axis", "xyz", [1.0, 0.0, 0.0])?;
        axis = Unit::try_new(Vector3::from(a), 1e-12)
            .ok_or_else(|| fail(format!("axis xyz {a:?} has zero length")))?;
    }

    let (mut lower, mut upper, mut velocity) = (0.0, 0.0, 0.0);
    let limit = child(node, "limit");
    match (kind, limit) {
        (Kind::Revolute | Kind::Prismatic, None) => {
            return Err(fail(format!("{} joint has no <limit>", kind_name(kind))))
        }
        (Kind::Continuous, None) => {
            (lower, upper, velocity) = (f64::NEG_INFINITY, f64::INFINITY, f64::INFINITY);
        }
        (Kind::Revolute | Kind::Continuous | Kind::Prismatic, Some(limit)) => {
            let number = |attr: &str, default: Option<f64>| match limit.attribute(attr) {
                None => default.ok_or_else(|| fail(format!("<limit> has no {attr} attribute"))),
                Some(text) => numbers::<1>(text)
                    .map(|[x]| x)
                    .map_err(|p| fail(format!("limit {attr} {p}"))),
            };
            lower = number("lower", Some(0.0))?;
            upper = number("upper", Some(0.0))?;
            velocity = number("velocity", None)?;
            if velocity < 0.0 {
                return Err(fail(format!("limit velocity {velocity} is negative")));
            }
            if kind == Kind::Continuous {
                (lower, upper) = (f64::NEG_INFINITY, f64::INFINITY);
            } else if lower > upper {
                return Err(fail(format!("limit lower {lower} exceeds upper {upper}")));
            }
        }
        // fixed, floating, planar: no limits to read
        _ => {}
    }
    Ok(UrdfJoint {
        name,
        kind,
        parent,
        child: child_link,
        parent_from_joint: rpy_isometry(xyz, rpy),
        axis,
        lower,
        upper,
        velocity,
    })
}

/// Exactly `N` finite numbers separated by white space; the error quotes the text.
fn numbers<const N: usize>(text: &str) -> std::result::Result<[f64; N], String> {
    let mut out = [0.0; N];
    let mut count = 0;
    for token in text.split_whitespace() {
        let x: f64 = token
            .parse()
            .map_err(|_| format!("{text:?}: {token:?} is not a number"))?;
        if !x.is_finite() {
            return Err(format!("{text:?}: {token:?} is not finite"));
        }
        if count < N {
            out[count] = x;
        }
        count += 1;
    }
    if count != N {
        return Err(format!("{text:?}: expected {N} numbers, found {count}"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{kr210, sda5f};
    use nalgebra::{DVector, Matrix6xX};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::fmt::Write as _;
    use std::path::PathBuf;

    fn urdf_path(file: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("urdf")
            .join(file)
    }

    /// Largest differences between two chains' results at `q`: (FK translation in m, FK rotation
    /// angle in rad, max |ΔJ|).
    fn differences(
        a: &Isometry3<f64>,
        b: &Isometry3<f64>,
        ja: &Matrix6xX<f64>,
        jb: &Matrix6xX<f64>,
    ) -> (f64, f64, f64) {
        (
            (a.translation.vector - b.translation.vector).norm(),
            a.rotation.angle_to(&b.rotation),
            (ja - jb).abs().max(),
        )
    }

    fn max3(acc: &mut (f64, f64, f64), d: (f64, f64, f64)) {
        acc.0 = acc.0.max(d.0);
        acc.1 = acc.1.max(d.1);
        acc.2 = acc.2.max(d.2);
    }

    fn random_within_limits(chain: &SerialChain, rng: &mut ChaCha8Rng) -> DVector<f64> {
        DVector::from_iterator(
            chain.dof(),
            chain
                .joints
                .iter()
                .map(|j| rng.gen_range(j.lower_rad..=j.upper_rad)),
        )
    }

    #[test]
    fn kr210_urdf_equals_the_hand_written_chain() {
        let parsed = load_urdf_chain(&urdf_path("kr210l150.urdf"), "base_link", "tool0").unwrap();
        let hand = kr210::kr210_l150();
        assert_eq!(parsed.dof(), 6);
        for (p, h) in parsed.joints.iter().zip(&hand.joints) {
            assert_eq!(p.name, h.name);
            assert_eq!(p.axis, h.axis, "{}", p.name);
            // the same bits: the file prints radians(deg) to round-trip
            assert_eq!(
                (p.lower_rad, p.upper_rad, p.max_velocity_rad_s),
                (h.lower_rad, h.upper_rad, h.max_velocity_rad_s),
                "{}",
                p.name
            );
        }
        let mut rng = ChaCha8Rng::seed_from_u64(210);
        let mut worst = (0.0, 0.0, 0.0);
        for _ in 0..500 {
            let q = random_within_limits(&hand, &mut rng);
            let d = differences(
                &parsed.forward(&q).unwrap(),
                &hand.forward(&q).unwrap(),
                &parsed.jacobian(&q).unwrap(),
                &hand.jacobian(&q).unwrap(),
            );
            max3(&mut worst, d);
        }
        eprintln!("kr210 URDF vs hand-written, 500 poses: max |Δp| {:e} m, max Δangle {:e} rad, max |ΔJ| {:e}", worst.0, worst.1, worst.2);
        assert!(
            worst.0 < 1e-9 && worst.1 < 1e-9 && worst.2 < 1e-9,
            "{worst:?}"
        );
    }

    /// The URDF has the torso as joint 0 of each arm chain; the hand-written arm takes the torso
    /// angle as a parameter. Compared at random torso angles: FK, the arm columns 1..8 of the
    /// Jacobian, and the torso column against a finite difference of the hand-written chain in
    /// its torso parameter.
    #[test]
    fn sda5f_urdf_equals_the_hand_written_arms_with_the_torso_as_joint_0() {
        let path = urdf_path("sda5f.urdf");
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (tip, hand_arm) in [
            (
                "arm_left_link_tool0",
                sda5f::left_arm as fn(f64) -> SerialChain,
            ),
            ("arm_right_link_tool0", sda5f::right_arm),
        ] {
            let parsed = load_urdf_chain(&path, "base_link", tip).unwrap();
            let reference = hand_arm(0.0);
            assert_eq!(parsed.dof(), 8, "{tip}");
            let torso = &parsed.joints[0];
            assert_eq!(torso.name, "torso_joint_b1");
            assert_eq!(
                (torso.lower_rad, torso.upper_rad),
                (sda5f::TORSO_LOWER_RAD, sda5f::TORSO_UPPER_RAD)
            );
            #[allow(clippy::approx_constant)] // the URDF's literal 3.14 rad/s
            let torso_speed = 3.14;
            assert_eq!(torso.max_velocity_rad_s, torso_speed);
            for (p, h) in parsed.joints[1..].iter().zip(&reference.joints) {
                assert_eq!(p.name, h.name);
                assert_eq!(p.axis, h.axis, "{}", p.name);
                assert_eq!(
                    (p.lower_rad, p.upper_rad, p.max_velocity_rad_s),
                    (h.lower_rad, h.upper_rad, h.max_velocity_rad_s),
                    "{}",
                    p.name
                );
            }
            let mut worst = (0.0, 0.0, 0.0);
            let mut worst_torso_column: f64 = 0.0;
            for _ in 0..500 {
                let q_all = random_within_limits(&parsed, &mut rng);
                let torso_rad = q_all[0];
                let q_arm = q_all.rows(1, 7).into_owned();
                let hand = hand_arm(torso_rad);
                let jp = parsed.jacobian(&q_all).unwrap();
                let d = differences(
                    &parsed.forward(&q_all).unwrap(),
                    &hand.forward(&q_arm).unwrap(),
                    &jp.columns(1, 7).into_owned(),
                    &hand.jacobian(&q_arm).unwrap(),
                );
                max3(&mut worst, d);
                let h = 1e-6;
                let tp = hand_arm(torso_rad + h).forward(&q_arm).unwrap();
                let tm = hand_arm(torso_rad - h).forward(&q_arm).unwrap();
                let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let ang = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                let c = jp.column(0);
                worst_torso_column = worst_torso_column
                    .max((c.fixed_rows::<3>(0) - lin).abs().max())
                    .max((c.fixed_rows::<3>(3) - ang).abs().max());
            }
            eprintln!("sda5f {tip} URDF vs hand-written, 500 poses: max |Δp| {:e} m, max Δangle {:e} rad, max |ΔJ| {:e}, torso column vs finite difference {:e}", worst.0, worst.1, worst.2, worst_torso_column);
            assert!(
                worst.0 < 1e-9 && worst.1 < 1e-9 && worst.2 < 1e-9,
                "{tip}: {worst:?}"
            );
            assert!(worst_torso_column < 1e-7, "{tip}: {worst_torso_column:e}");

            // from the torso link: the hand-written arm at torso 0 minus the torso origin
            let from_torso = load_urdf_chain(&path, "torso_link_b1", tip).unwrap();
            assert_eq!(from_torso.dof(), 7);
            let q = DVector::from_vec(vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]);
            let base_from_torso = rpy_isometry([0.045, 0.0, 0.7296], [0.0; 3]);
            let a = base_from_torso * from_torso.forward(&q).unwrap();
            let b = reference.forward(&q).unwrap();
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
            assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
        }
    }

    #[test]
    fn sda5f_urdf_reproduces_docs_robots_section_6() {
        let left = chain_from_urdf(
            include_str!("../urdf/sda5f.urdf"),
            "base_link",
            "arm_left_link_tool0",
        )
        .unwrap();
        let mut q = DVector::zeros(8);
        q[0] = std::f64::consts::FRAC_PI_2;
        let p = left.forward(&q).unwrap().translation.vector;
        assert!(
            (p - Vector3::new(-0.528881, 0.150, 1.452737)).norm() < 1e-5,
            "{p}"
        );
    }

    /// One movable joint of a random chain: an optional fixed joint before it, its origin, axis
    /// (not normalised), type and limits.
    struct Spec {
        fixed_before: Option<([f64; 3], [f64; 3])>,
        xyz: [f64; 3],
        rpy: [f64; 3],
        axis: [f64; 3],
        continuous: bool,
        lower: f64,
        upper: f64,
        velocity: f64,
    }

    fn random_triple(rng: &mut ChaCha8Rng, r: f64) -> [f64; 3] {
        [
            rng.gen_range(-r..r),
            rng.gen_range(-r..r),
            rng.gen_range(-r..r),
        ]
    }

    /// A random chain as a URDF text (links and joints in a shuffled order, a fixed world link
    /// above the base, side branches, fixed joints in between and after) and the same chain built
    /// by hand.
    fn random_chain(rng: &mut ChaCha8Rng) -> (String, SerialChain) {
        let n = rng.gen_range(1..=8);
        let specs: Vec<Spec> = (0..n)
            .map(|_| {
                let lower = rng.gen_range(-4.0..0.0);
                Spec {
                    fixed_before: rng
                        .gen_bool(0.3)
                        .then(|| (random_triple(rng, 0.5), random_triple(rng, 3.2))),
                    xyz: random_triple(rng, 0.6),
                    rpy: random_triple(rng, 3.2),
                    axis: loop {
                        let a = random_triple(rng, 2.0);
                        if Vector3::from(a).norm() > 0.1 {
                            break a;
                        }
                    },
                    continuous: rng.gen_bool(0.2),
                    lower,
                    upper: rng.gen_range(lower..4.0),
                    velocity: rng.gen_range(0.1..7.0),
                }
            })
            .collect();
        let tail: Vec<([f64; 3], [f64; 3])> = (0..rng.gen_range(0..3))
            .map(|_| (random_triple(rng, 0.3), random_triple(rng, 3.2)))
            .collect();

        let fmt = |v: [f64; 3]| format!("{} {} {}", v[0], v[1], v[2]);
        let mut links = vec!["world".to_string(), "base".to_string()];
        let mut joints = vec![format!(
            r#"<joint name="world_fixed" type="fixed"><parent link="world"/><child link="base"/><origin xyz="{}" rpy="{}"/></joint>"#,
            fmt(random_triple(rng, 1.0)),
            fmt(random_triple(rng, 3.0))
        )];
        let mut parent = "base".to_string();
        let mut next = 0;
        let mut link = |links: &mut Vec<String>| {
            next += 1;
            let name = format!("l{next}");
            links.push(name.clone());
            name
        };
        let mut hand_joints = Vec::new();
        for (i, s) in specs.iter().enumerate() {
            let mut pending = Isometry3::identity();
            if let Some((xyz, rpy)) = s.fixed_before {
                let child = link(&mut links);
                joints.push(format!(
                    r#"<joint name="f{i}" type="fixed"><parent link="{parent}"/><child link="{child}"/><origin xyz="{}" rpy="{}"/></joint>"#,
                    fmt(xyz),
                    fmt(rpy)
                ));
                pending = rpy_isometry(xyz, rpy);
                parent = child;
            }
            let child = link(&mut links);
            let limit = if s.continuous {
                // continuous: limits are ignored, velocity kept
                format!(r#"<limit lower="-1" upper="1" velocity="{}"/>"#, s.velocity)
            } else {
                format!(
                    r#"<limit lower="{}" upper="{}" effort="10" velocity="{}"/>"#,
                    s.lower, s.upper, s.velocity
                )
            };
            joints.push(format!(
                r#"<joint name="j{i}" type="{}"><origin xyz="{}" rpy="{}"/><parent link="{parent}"/><child link="{child}"/><axis xyz="{}"/>{limit}<dynamics damping="0.1"/></joint>"#,
                if s.continuous { "continuous" } else { "revolute" },
                fmt(s.xyz),
                fmt(s.rpy),
                fmt(s.axis),
            ));
            // a side branch that is not on the chain (prismatic: allowed off the chain)
            if rng.gen_bool(0.3) {
                let side = link(&mut links);
                joints.push(format!(
                    r#"<joint name="side{i}" type="prismatic"><parent link="{parent}"/><child link="{side}"/><limit upper="0.1" velocity="1"/></joint>"#
                ));
            }
            hand_joints.push(Joint {
                name: format!("j{i}"),
                parent_from_joint: pending * rpy_isometry(s.xyz, s.rpy),
                axis: Unit::new_normalize(Vector3::from(s.axis)),
                lower_rad: if s.continuous {
                    f64::NEG_INFINITY
                } else {
                    s.lower
                },
                upper_rad: if s.continuous { f64::INFINITY } else { s.upper },
                max_velocity_rad_s: s.velocity,
            });
            parent = child;
        }
        let mut last_from_tool = Isometry3::identity();
        for (k, (xyz, rpy)) in tail.iter().enumerate() {
            let child = link(&mut links);
            joints.push(format!(
                r#"<joint name="t{k}" type="fixed"><parent link="{parent}"/><child link="{child}"/><origin xyz="{}" rpy="{}"/></joint>"#,
                fmt(*xyz),
                fmt(*rpy)
            ));
            last_from_tool *= rpy_isometry(*xyz, *rpy);
            parent = child;
        }
        let tip = parent;
        let mut elements: Vec<String> = links
            .iter()
            .map(|l| {
                format!(r#"<link name="{l}"><visual><geometry><mesh filename="package://x/{l}.stl"/></geometry></visual></link>"#)
            })
            .chain(joints)
            .collect();
        // shuffle (Fisher-Yates): element order does not matter in URDF
        for i in (1..elements.len()).rev() {
            elements.swap(i, rng.gen_range(0..=i));
        }
        let mut xml = String::from("<?xml version=\"1.0\"?>\n<robot name=\"random\">\n");
        for e in elements {
            let _ = writeln!(xml, "  {e}");
        }
        xml.push_str("</robot>\n");
        let hand = SerialChain {
            name: format!("random:base->{tip}"),
            joints: hand_joints,
            last_from_tool,
        };
        (xml, hand)
    }

    #[test]
    fn random_chains_written_as_urdf_parse_back_to_the_same_kinematics() {
        let mut rng = ChaCha8Rng::seed_from_u64(2024);
        let mut worst = (0.0, 0.0, 0.0);
        for case in 0..300 {
            let (xml, hand) = random_chain(&mut rng);
            let tip = hand
                .name
                .rsplit("->")
                .next()
                .unwrap_or_default()
                .to_string();
            let parsed = chain_from_urdf(&xml, "base", &tip)
                .unwrap_or_else(|e| panic!("case {case}: {e}\n{xml}"));
            assert_eq!(parsed.name, hand.name);
            assert_eq!(parsed.dof(), hand.dof(), "case {case}");
            for (p, h) in parsed.joints.iter().zip(&hand.joints) {
                assert_eq!(p.name, h.name);
                assert!((p.axis.into_inner() - h.axis.into_inner()).norm() < 1e-15);
                assert_eq!(
                    (p.lower_rad, p.upper_rad, p.max_velocity_rad_s),
                    (h.lower_rad, h.upper_rad, h.max_velocity_rad_s),
                    "case {case} joint {}",
                    p.name
                );
            }
            for _ in 0..10 {
                let q = DVector::from_iterator(
                    hand.dof(),
                    hand.joints
                        .iter()
                        .map(|j| rng.gen_range(j.lower_rad.max(-7.0)..=j.upper_rad.min(7.0))),
                );
                let d = differences(
                    &parsed.forward(&q).unwrap(),
                    &hand.forward(&q).unwrap(),
                    &parsed.jacobian(&q).unwrap(),
                    &hand.jacobian(&q).unwrap(),
                );
                max3(&mut worst, d);
            }
        }
        eprintln!("300 random chains x 10 poses, URDF round trip: max |Δp| {:e} m, max Δangle {:e} rad, max |ΔJ| {:e}", worst.0, worst.1, worst.2);
        assert!(
            worst.0 < 1e-9 && worst.1 < 1e-9 && worst.2 < 1e-9,
            "{worst:?}"
        );
    }

    const GOOD: &str = r#"<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="ab" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1"/></joint>
  <joint name="bc" type="fixed"><parent link="b"/><child link="c"/><origin xyz="1 0 0"/></joint>
</robot>"#;

    fn with_joint(joint: &str) -> String {
        GOOD.replace("</robot>", &format!("{joint}</robot>"))
    }

    fn error_of(xml: &str, base: &str, tip: &str) -> String {
        match chain_from_urdf(xml, base, tip) {
            Ok(chain) => panic!("expected an error, got {chain:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn malformed_urdf_gives_one_line_errors_naming_the_problem() {
        let many_links: String = (0..20).map(|i| format!(r#"<link name="m{i}"/>"#)).collect();
        let cases: Vec<(String, &str, &str, &str)> = vec![
            ("not xml <".into(), "a", "c", "URDF: not XML:"),
            ("".into(), "a", "c", "not XML"),
            ("<sdf/>".into(), "a", "c", "no <robot> root element (found <sdf>)"),
            (GOOD.into(), "nope", "c", r#"unknown base_link "nope" (links: "a", "b", "c")"#),
            (GOOD.into(), "a", "zz", r#"unknown tip_link "zz""#),
            (
                GOOD.replace("</robot>", &format!("{many_links}</robot>")),
                "a",
                "zz",
                "and 15 more)",
            ),
            (GOOD.into(), "c", "a", r#"no chain from base_link "c" to tip_link "a": "a" is not below "c" (its root link is "a")"#),
            (GOOD.into(), "b", "a", "is not below"),
            (
                with_joint(r#"<link name="d"/><joint name="dc" type="fixed"><parent link="d"/><child link="c"/></joint>"#),
                "a",
                "c",
                r#"link "c" has two parent joints, "bc" and "dc""#,
            ),
            (
                GOOD.replace("<link name=\"a\"/>", "<link name=\"a\"/><link name=\"x\"/><link name=\"y\"/>")
                    .replace("</robot>", r#"<joint name="xy" type="fixed"><parent link="x"/><child link="y"/></joint><joint name="yx" type="fixed"><parent link="y"/><child link="x"/></joint></robot>"#),
                "a",
                "c",
                "the joints form a loop through link",
            ),
            (
                GOOD.replace(r#"<parent link="b"/><child link="c"/>"#, r#"<parent link="c"/><child link="c"/>"#),
                "a",
                "c",
                "loop through link \"c\"",
            ),
            (GOOD.replace("0 0 1\" rpy", "0 x 1\" rpy"), "a", "c", r#"joint "ab": origin xyz "0 x 1": "x" is not a number"#),
            (GOOD.replace("rpy=\"0 0 0\"", "rpy=\"0 0\""), "a", "c", r#"joint "ab": origin rpy "0 0": expected 3 numbers, found 2"#),
            (GOOD.replace("rpy=\"0 0 0\"", "rpy=\"0 0 NaN\""), "a", "c", r#""NaN" is not finite"#),
            (GOOD.replace("upper=\"1\"", "upper=\"1e999\""), "a", "c", r#"joint "ab": limit upper "1e999": "1e999" is not finite"#),
            (GOOD.replace("lower=\"-1\"", "lower=\"low\""), "a", "c", r#"limit lower "low""#),
            (GOOD.replace("velocity=\"1\"", "velocity=\"-1\""), "a", "c", "limit velocity -1 is negative"),
            (GOOD.replace("velocity=\"1\"", ""), "a", "c", "<limit> has no velocity attribute"),
            (GOOD.replace("lower=\"-1\"", "lower=\"2\""), "a", "c", "limit lower 2 exceeds upper 1"),
            (GOOD.replace("<limit lower=\"-1\" upper=\"1\" velocity=\"1\"/>", ""), "a", "c", r#"joint "ab": revolute joint has no <limit>"#),
            (GOOD.replace("0 0 1\"/>", "0 0 0\"/>"), "a", "c", r#"joint "ab": axis xyz [0.0, 0.0, 0.0] has zero length"#),
            (GOOD.replace("type=\"fixed\"", "type=\"hinge\""), "a", "c", r#"joint "bc": unknown joint type "hinge""#),
            (GOOD.replace(" type=\"fixed\"", ""), "a", "c", r#"joint "bc": no type attribute"#),
            (GOOD.replace("type=\"revolute\"", "type=\"prismatic\""), "a", "c", r#"joint "ab" on the chain from "a" to "c" is prismatic: only revolute, continuous and fixed joints are supported"#),
            (GOOD.replace("type=\"fixed\"", "type=\"floating\""), "a", "c", "is floating"),
            (GOOD.replace("<child link=\"c\"/>", "<child link=\"q\"/>"), "a", "c", r#"joint "bc": child link "q" is not a declared <link>"#),
            (GOOD.replace("<parent link=\"b\"/>", ""), "a", "c", r#"joint "bc": no <parent> element"#),
            (GOOD.replace("<child link=\"c\"/>", "<child/>"), "a", "c", "<child> has no link attribute"),
            (GOOD.replace("<link name=\"c\"/>", "<link name=\"c\"/><link name=\"a\"/>"), "a", "c", r#"link "a" is declared twice"#),
            (with_joint(r#"<joint name="ab" type="fixed"><parent link="a"/><child link="c"/></joint>"#), "a", "c", r#"joint "ab" is declared twice"#),
            (GOOD.replace("<link name=\"c\"/>", "<link/>"), "a", "c", "<link> at line 2 has no name attribute"),
            (GOOD.replace("<joint name=\"bc\"", "<joint"), "a", "c", "<joint> at line 5 has no name attribute"),
            // names from the file are quoted: a line break in a name stays on one line
            (GOOD.replace("name=\"bc\" type=\"fixed\"", "name=\"b&#10;c\" type=\"hinge\""), "a", "c", r#"joint "b\nc": unknown joint type"#),
        ];
        for (xml, base, tip, expected) in &cases {
            let message = error_of(xml, base, tip);
            assert!(
                message.contains(expected),
                "expected {expected:?} in {message:?} for\n{xml}"
            );
            assert!(!message.contains('\n'), "not one line: {message:?}");
            assert!(message.starts_with("URDF: "), "{message:?}");
        }
    }

    #[test]
    fn supported_elements_and_conventions() {
        // continuous joint, defaults (no origin, no axis), ignored elements, tip = base
        let xml = r#"<?xml version="1.0"?>
<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="a">
    <inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><geometry><mesh filename="package://robot_support/meshes/a.stl"/></geometry></visual>
    <collision><geometry><box size="1 1 1"/></geometry></collision>
  </link>
  <link name="b"/>
  <link name="c"/>
  <link name="finger"/>
  <joint name="ab" type="continuous"><parent link="a"/><child link="b"/></joint>
  <joint name="bc" type="continuous"><parent link="b"/><child link="c"/>
    <axis xyz="0 0 2"/><limit velocity="2.5" effort="1"/><dynamics damping="1"/>
    <safety_controller k_velocity="1"/><calibration rising="0"/></joint>
  <joint name="finger" type="prismatic"><parent link="c"/><child link="finger"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.04" velocity="0.1"/>
    <mimic joint="bc" multiplier="2"/></joint>
  <transmission name="t"><type>SimpleTransmission</type><joint name="ab"/></transmission>
  <gazebo><plugin name="p" filename="libp.so"><joint>ab</joint></plugin></gazebo>
  <xacro:property name="unused" value="1"/>
</robot>"#;
        let chain = chain_from_urdf(xml, "a", "c").unwrap();
        assert_eq!(chain.name, "r:a->c");
        assert_eq!(chain.dof(), 2);
        let (ab, bc) = (&chain.joints[0], &chain.joints[1]);
        assert_eq!(ab.axis, Vector3::x_axis(), "default axis 1 0 0");
        assert_eq!(ab.parent_from_joint, Isometry3::identity());
        assert_eq!(
            (ab.lower_rad, ab.upper_rad),
            (f64::NEG_INFINITY, f64::INFINITY)
        );
        assert_eq!(
            ab.max_velocity_rad_s,
            f64::INFINITY,
            "no <limit>: no velocity limit"
        );
        assert_eq!(bc.axis, Vector3::z_axis(), "normalised");
        assert_eq!(bc.max_velocity_rad_s, 2.5);
        let q = DVector::from_vec(vec![100.0, -100.0]);
        assert!(chain.within_limits(&q));
        assert_eq!(chain.clamp_to_limits(&q).unwrap(), q);
        // needs finite limits: refused with an error naming the joint, not run unbounded
        let safety = crate::SafetyLayer::new(chain.clone(), crate::SafetyConfig::default(), 0.004);
        assert!(safety.is_err_and(|e| e.to_string().contains("joint ab")));
        // the prismatic finger beside the chain is fine; on the chain it is not
        assert!(chain_from_urdf(xml, "a", "finger")
            .is_err_and(|e| e.to_string().contains("\"finger\" on the chain")));
        // tip = base: no joints; fixed-only chains give last_from_tool = base_from_tip
        assert_eq!(chain_from_urdf(xml, "b", "b").unwrap().dof(), 0);
        let fixed_only = chain_from_urdf(GOOD, "b", "c").unwrap();
        assert_eq!(fixed_only.dof(), 0);
        let p = fixed_only.forward(&DVector::zeros(0)).unwrap();
        assert_eq!(p.translation.vector, Vector3::new(1.0, 0.0, 0.0));
        // rpy is fixed-axis roll-pitch-yaw: R = Rz(y) Ry(p) Rx(r)
        let (r, p, y) = (0.3, -0.7, 1.1);
        let rotated = GOOD.replace("rpy=\"0 0 0\"", &format!("rpy=\"{r} {p} {y}\""));
        let chain = chain_from_urdf(&rotated, "a", "b").unwrap();
        let expected = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), y)
            * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), p)
            * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r);
        assert!(
            chain.joints[0]
                .parent_from_joint
                .rotation
                .angle_to(&expected)
                < 1e-15
        );
        // the fixed joint after the last movable one is the tool offset
        let chain = chain_from_urdf(GOOD, "a", "c").unwrap();
        assert_eq!(
            chain.last_from_tool.translation.vector,
            Vector3::new(1.0, 0.0, 0.0)
        );
        let tool = chain
            .forward(&DVector::from_element(1, std::f64::consts::FRAC_PI_2))
            .unwrap();
        assert!((tool.translation.vector - Vector3::new(0.0, 1.0, 1.0)).norm() < 1e-15);
    }

    #[test]
    fn file_errors_name_the_file() {
        let missing = urdf_path("no_such_robot.urdf");
        let message = load_urdf_chain(&missing, "a", "b").unwrap_err().to_string();
        assert!(message.starts_with("read URDF file \""), "{message}");
        assert!(message.contains("no_such_robot.urdf"), "{message}");
        let message = load_urdf_chain(&urdf_path("kr210l150.urdf"), "base_link", "tool9")
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("kr210l150.urdf\": unknown tip_link \"tool9\""),
            "{message}"
        );
        assert!(message.contains("and 1 more)"), "{message}");
        assert!(!message.contains('\n'));
    }

    /// Seeded fuzzing: random cuts, duplications and byte flips of valid URDFs, and random
    /// strings, never panic; every error is one line.
    #[test]
    fn no_panic_on_mangled_input() {
        let sources = [
            GOOD.to_string(),
            include_str!("../urdf/kr210l150.urdf").to_string(),
            random_chain(&mut ChaCha8Rng::seed_from_u64(1)).0,
        ];
        let alphabet: Vec<char> = "<>/=\" aAbcjlmnoprstxyz0123456789.-e&;#\n"
            .chars()
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let (mut ok, mut errors) = (0, 0);
        for case in 0..3000 {
            let mut text: Vec<char> = sources[case % sources.len()].chars().collect();
            for _ in 0..rng.gen_range(1..4) {
                if text.is_empty() {
                    break;
                }
                let i = rng.gen_range(0..text.len());
                let j = rng.gen_range(i..=text.len().min(i + 40));
                match rng.gen_range(0..4) {
                    0 => {
                        text.drain(i..j);
                    }
                    1 => {
                        let copy: Vec<char> = text[i..j].to_vec();
                        let k = rng.gen_range(0..=text.len());
                        text.splice(k..k, copy);
                    }
                    2 => text[i] = alphabet[rng.gen_range(0..alphabet.len())],
                    _ => {
                        text = (0..rng.gen_range(0..60))
                            .map(|_| alphabet[rng.gen_range(0..alphabet.len())])
                            .collect()
                    }
                }
            }
            let text: String = text.into_iter().collect();
            for (base, tip) in [("a", "c"), ("base_link", "tool0"), ("base", "l3")] {
                match chain_from_urdf(&text, base, tip) {
                    Ok(chain) => {
                        ok += 1;
                        // whatever parsed is usable
                        let q = DVector::zeros(chain.dof());
                        let _ = chain.forward(&q);
                    }
                    Err(e) => {
                        errors += 1;
                        let m = e.to_string();
                        assert!(!m.contains('\n'), "case {case}: {m:?}");
                    }
                }
            }
        }
        eprintln!("mangled URDFs: {ok} parsed, {errors} errors, no panic");
        assert!(errors > 0 && ok > 0);
    }
}
