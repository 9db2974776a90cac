//! `vservo robot`: forward kinematics and the Jacobian of a URDF chain at given joint positions,
//! to check a robot model against the controller's pendant before servoing with it.

use anyhow::{bail, Context, Result};
use clap::Args;
use nalgebra::DVector;
use std::path::PathBuf;
use vservo_control::{load_urdf_chain, SerialChain};

#[derive(Args)]
pub struct RobotArgs {
    /// The URDF file.
    #[arg(long)]
    pub urdf: PathBuf,
    /// Base link of the chain.
    #[arg(long)]
    pub base: String,
    /// Tip link of the chain (the tool frame).
    #[arg(long)]
    pub tip: String,
    /// Joint positions q1,...,qn in radians, base to tip.
    #[arg(long, allow_hyphen_values = true)]
    pub joints: String,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The joint positions of `--joints`: one finite number per joint of `chain`, within its limits.
pub fn parse_joints(text: &str, chain: &SerialChain) -> Result<DVector<f64>> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| format!("--joints {text}: `{}` is not a finite number", x.trim()))
        })
        .collect::<Result<_>>()?;
    if v.len() != chain.dof() {
        bail!(
            "--joints {text}: {} values for the {} joints of {} ({})",
            v.len(),
            chain.dof(),
            chain.name,
            chain
                .joints
                .iter()
                .map(|j| j.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let q = DVector::from_vec(v);
    for (j, (joint, x)) in chain.joints.iter().zip(q.iter()).enumerate() {
        if *x < joint.lower_rad || *x > joint.upper_rad {
            bail!(
                "--joints {text}: joint {} ({}) = {x} rad is outside its limits [{}, {}]",
                j + 1,
                joint.name,
                joint.lower_rad,
                joint.upper_rad
            );
        }
    }
    Ok(q)
}

/// `base_from_tip` (translation and rotation matrix) and the 6 × n geometric Jacobian (rows vx,
/// vy, vz, wx, wy, wz in the base frame) as JSON.
pub fn kinematics_json(chain: &SerialChain, q: &DVector<f64>) -> Result<serde_json::Value> {
    let pose = chain.forward(q)?;
    let r = pose.rotation.to_rotation_matrix();
    let j = chain.jacobian(q)?;
    let rows = |m: &dyn Fn(usize, usize) -> f64, n: usize, c: usize| -> Vec<Vec<f64>> {
        (0..n).map(|i| (0..c).map(|k| m(i, k)).collect()).collect()
    };
    Ok(serde_json::json!({
        "chain": chain.name,
        "joints": chain.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
        "q_rad": q.iter().copied().collect::<Vec<_>>(),
        "base_from_tip": {
            "xyz_m": [pose.translation.x, pose.translation.y, pose.translation.z],
            "rotation": rows(&|i, k| r[(i, k)], 3, 3),
        },
        "jacobian": rows(&|i, k| j[(i, k)], 6, chain.dof()),
    }))
}

/// Run `vservo robot`.
pub fn run(a: RobotArgs) -> Result<()> {
    let chain = load_urdf_chain(&a.urdf, &a.base, &a.tip)?;
    let q = parse_joints(&a.joints, &chain)?;
    let v = kinematics_json(&chain, &q)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let pose = chain.forward(&q)?;
    let r = pose.rotation.to_rotation_matrix();
    println!("{}: {} joints", chain.name, chain.dof());
    println!(
        "base_from_tip xyz_m: [{:.6}, {:.6}, {:.6}]",
        pose.translation.x, pose.translation.y, pose.translation.z
    );
    for i in 0..3 {
        println!(
            "  R[{i}]: [{:+.6}, {:+.6}, {:+.6}]",
            r[(i, 0)],
            r[(i, 1)],
            r[(i, 2)]
        );
    }
    let j = chain.jacobian(&q)?;
    for (i, name) in ["vx", "vy", "vz", "wx", "wy", "wz"].iter().enumerate() {
        let row: Vec<String> = (0..chain.dof())
            .map(|k| format!("{:+.5}", j[(i, k)]))
            .collect();
        println!("  J {name}: [{}]", row.join(", "));
    }
    Ok(())
}
