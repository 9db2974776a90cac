//! `vservo demo`: the closed-loop demos on rendered frames.

use super::common::{finish_live, frame_compression, FramesArg, LiveArgs};
use crate::runtime::live::LiveLink;
use crate::runtime::recorder::RecordOptions;
use crate::runtime::run_folder;
use crate::runtime::summary::RunSummary;
use crate::runtime::trials;
use crate::tasks::full_task::trials::{run_trials, trial_scenario, RobustnessSpec};
use crate::tasks::full_task::{run_full_task_recorded, write_full_task_folder, FullTaskScenario};
use crate::tasks::peg_in_hole::{demo_peg_in_hole_recorded, PegInHoleScenario};
use crate::tasks::pre_align::episode::demo_pre_align_shard;
use crate::tasks::pre_align::scenario::PreAlignScenario;
use anyhow::Result;
use clap::{Args, ValueEnum};
use std::path::Path;
use std::path::PathBuf;

#[derive(Clone, Copy, ValueEnum)]
pub enum DemoName {
    /// Step 1 of the dual-arm method: both arms servo four markers each to a taught
    /// pre-alignment pose, seen by the fixed head camera.
    PreAlign,
    /// The full plug-socket task: step 1 (pre-alignment with planning from the paper's initial
    /// error), then step 2 (multi-task IBVS with the fixed and the mobile camera).
    PlugSocket,
    /// The full cup-lid task (section 6.3): as plug-socket with the cup held vertically by the
    /// left arm and the lid by the right arm.
    CupLid,
    /// The three-phase peg-in-hole assembly of uncalibrated-peg-in-hole: KR210 on a rotation
    /// plate, uncalibrated adaptive servoing of the rod to O_m, PTP insertion into the probe
    /// (compared with IBVS on the same coarse calibration).
    PegInHole,
}

#[derive(Args)]
pub struct DemoArgs {
    /// Which demo.
    pub demo: DemoName,
    /// Built-in scenario (`pre-align`, `plug-socket`) or a scenario file (JSON); default:
    /// `pre-align` (see --print-scenario).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Servo straight to the final features, without visual path planning.
    #[arg(long)]
    pub no_planning: bool,
    /// Run folder; default: a new folder under runs/.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the start poses and of the image noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of Monte-Carlo trials (seeds seed, seed+1, ...). With `plug-socket` the trials
    /// keep the magnitudes of the paper's initial error and draw its directions at random.
    #[arg(long, default_value_t = 1)]
    pub trials: usize,
    /// Camera file (ROS camera_info YAML) with the head camera's intrinsics and distortion.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// The papers' printed forms: every deviation listed in docs/papers.md ("Deviations from
    /// the papers") that has a setting is turned off in the scenario (built-in or file), which
    /// gets the name suffix `-paper`; `--print-scenario` shows the result.
    #[arg(long)]
    pub paper: bool,
    /// Print the scenario as JSON and exit.
    #[arg(long)]
    pub print_scenario: bool,
    /// Record the run as MCAP to this file (default: run.mcap in the run folder; with --trials,
    /// the first trial; plug-socket / cup-lid record single runs only).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Do not write run.mcap.
    #[arg(long)]
    pub no_record: bool,
    /// plug-socket: run this one seed with the Monte-Carlo perturbations of --trials (random
    /// error directions, 0.5 px measurement noise, calibration errors), e.g. to look at a
    /// failed trial.
    #[arg(long)]
    pub perturbed: bool,
    /// With --trials N (demo pre-align): run only shard I of N of the batch, the contiguous
    /// block of trials I*N_trials/N .. (I+1)*N_trials/N with their batch-wide indices and seeds;
    /// the trials.csv rows of shards 0/N .. N-1/N one after the other are the whole batch's.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// How recorded frames are stored: raw (bit-exact), png (lossless) or jpeg (lossy).
    #[arg(long, value_enum, default_value_t = FramesArg::Raw)]
    pub frames: FramesArg,
    #[command(flatten)]
    pub live: LiveArgs,
}

/// The recording of a demo: `--record FILE` (default `run.mcap` in the run folder) unless
/// `--no-record`, frames as `--frames`; streamed to `live` too (only there with `--no-record`).
pub fn demo_record_options(
    a: &DemoArgs,
    out: &std::path::Path,
    live: Option<&LiveLink>,
) -> Option<crate::runtime::recorder::RecordOptions> {
    (!a.no_record || live.is_some()).then(|| crate::runtime::recorder::RecordOptions {
        path: a.record.clone().unwrap_or_else(|| out.join("run.mcap")),
        frames: frame_compression(a.frames),
        live: live.cloned(),
        live_only: a.no_record,
    })
}

/// Run `vservo demo`.
pub fn run(a: DemoArgs) -> Result<()> {
    if a.shard.is_some() && !matches!(a.demo, DemoName::PreAlign) {
        anyhow::bail!("--shard is for demo pre-align --trials N");
    }
    let live = if a.print_scenario {
        None
    } else {
        a.live.start()?
    };
    let l = live.as_ref();
    match a.demo {
        DemoName::PegInHole => peg_in_hole(a, l),
        DemoName::PlugSocket | DemoName::CupLid => full_task(a, l),
        DemoName::PreAlign => pre_align(a, l),
    }?;
    finish_live(live)
}

/// Ends a demo: where the recording went, the one-line result, the run folder.
fn report<D>(s: &RunSummary<D>, record: Option<&RecordOptions>, out: &Path) {
    if let Some(r) = record.filter(|r| !r.live_only) {
        println!("recording: {}", r.path.display());
    }
    println!("{s}");
    println!("run folder: {}", out.display());
}

fn peg_in_hole(a: DemoArgs, live: Option<&LiveLink>) -> Result<()> {
    let scenario = match &a.scenario {
        Some(p) => PegInHoleScenario::load(Path::new(p))?,
        None => PegInHoleScenario::default(),
    };
    let scenario = if a.paper {
        scenario.paper_exact()
    } else {
        scenario
    };
    if a.print_scenario {
        println!("{}", serde_json::to_string_pretty(&scenario)?);
        return Ok(());
    }
    if a.no_planning || a.camera.is_some() {
        anyhow::bail!("demo peg-in-hole takes only --scenario, --seed, --trials and --out");
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| run_folder::default_run_dir("peg-in-hole"));
    let record = demo_record_options(&a, &out, live);
    let s = demo_peg_in_hole_recorded(&scenario, &out, a.seed, a.trials, record.as_ref())?;
    let (ad, ib) = (&s.details.adaptive, &s.details.ibvs);
    println!(
        "adaptive: converged={}/{} inserted={}/{} min_clearance={:.3}mm | ibvs (coarse calibration): converged={}/{} inserted={}/{} min_clearance={:.3}mm | first trial status={}",
        ad.converged, ad.trials, ad.inserted, ad.trials, ad.min_clearance_mm,
        ib.converged, ib.trials, ib.inserted, ib.trials, ib.min_clearance_mm,
        s.status
    );
    report(&s, record.as_ref(), &out);
    Ok(())
}

fn full_task(a: DemoArgs, live: Option<&LiveLink>) -> Result<()> {
    let demo_name = if matches!(a.demo, DemoName::CupLid) {
        "cup-lid"
    } else {
        "plug-socket"
    };
    let scenario = FullTaskScenario::by_name_or_file(a.scenario.as_deref().unwrap_or(demo_name))?;
    let scenario = if a.paper {
        scenario.paper_exact()
    } else {
        scenario
    };
    if a.print_scenario {
        println!("{}", serde_json::to_string_pretty(&scenario)?);
        return Ok(());
    }
    if a.no_planning || a.camera.is_some() {
        anyhow::bail!("demo plug-socket takes only --scenario, --seed, --trials and --out (--no-planning and --camera are for demo pre-align)");
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| run_folder::default_run_dir(demo_name));
    if a.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    let spec = RobustnessSpec::default();
    if a.trials > 1 {
        if a.record.is_some() {
            anyhow::bail!("demo {demo_name} --trials N is not recorded; record one trial with --perturbed --seed S --record FILE");
        }
        let threads = trials::default_threads(a.trials)?;
        let s = run_trials(&scenario, &spec, &out, a.seed, a.trials, threads)?;
        let w = &scenario.step1.world_error;
        println!(
            "perturbations: noise {} px, intrinsics +-{:.0} %, camera poses +-{} mm / {} deg; world (controller keeps nominal): grasp +-{} mm / {} deg, geometry +-{} mm, joint zeros +-{} deg, link lengths +-{} mm; success: converged within 5 mm / 2 deg",
            spec.measurement_noise_px,
            100.0 * spec.calibration_error.intrinsics_fraction,
            spec.calibration_error.position_mm,
            spec.calibration_error.orientation_deg,
            w.grasp_mm,
            w.grasp_deg,
            w.geometry_mm,
            w.joint_zero_deg,
            w.link_length_mm
        );
        report(&s, None, &out);
        return Ok(());
    }
    let scenario = if a.perturbed {
        trial_scenario(&scenario, &spec)
    } else {
        scenario
    };
    let bar =
        indicatif::ProgressBar::new((scenario.step1.control.max_steps + scenario.max_steps) as u64)
            .with_prefix(demo_name);
    let record = demo_record_options(&a, &out, live);
    let outcome = run_full_task_recorded(&scenario, a.seed, Some(&bar), record.as_ref())?;
    bar.finish_and_clear();
    let s = write_full_task_folder(&out, &scenario, a.seed, &outcome)?;
    println!("switches: {:?}", s.details.switches);
    report(&s, record.as_ref(), &out);
    Ok(())
}

fn pre_align(a: DemoArgs, live: Option<&LiveLink>) -> Result<()> {
    let mut scenario = match &a.scenario {
        Some(p) => PreAlignScenario::by_name_or_file(p)?,
        None => PreAlignScenario::builtin(),
    };
    if a.no_planning {
        scenario.control.planning.enabled = false;
    }
    if let Some(path) = &a.camera {
        scenario.camera.intrinsics = Some(vservo_calib::CameraInfo::load(path)?.camera);
        scenario.validate()?;
    }
    if a.paper {
        scenario = scenario.paper_exact();
    }
    if a.print_scenario {
        println!("{}", serde_json::to_string_pretty(&scenario)?);
        return Ok(());
    }
    if a.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| run_folder::default_run_dir("pre-align"));
    let record = demo_record_options(&a, &out, live);
    let shard = match &a.shard {
        Some(t) => trials::Shard::parse(t)?,
        None => trials::Shard::WHOLE,
    };
    let s = demo_pre_align_shard(&scenario, &out, a.seed, a.trials, shard, record.as_ref())?;
    if let Some(u) = &s.details.unplanned {
        println!(
            "without planning: converged={} steps={} min_border_margin={:.1}px status={}",
            u.converged, u.steps, u.details.min_border_margin_px, u.status
        );
    }
    report(&s, record.as_ref(), &out);
    Ok(())
}
