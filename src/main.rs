//! The `vservo` command line.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use vservo::scenario::PreAlignScenario;
use vservo::{demo, run_folder, track_blobs, track_line};
use vservo_vision::{BlobKind, BlobParams, Polarity};

#[derive(Parser)]
#[command(
    name = "vservo",
    version,
    about = "Perception-first visual servoing: rendered, recorded or live frames -> features -> robot commands"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Closed-loop demos on rendered frames (no hardware).
    Demo(DemoArgs),
    /// Track grey-level blobs through an image sequence from seed pixels in the first frame.
    TrackBlobs(TrackBlobsArgs),
    /// Track one straight edge (moving edges) through an image sequence from two points on it.
    TrackLine(TrackLineArgs),
    /// List the topics of an MCAP recording (schemas, message counts, time ranges).
    Info(InfoArgs),
    /// Feed the frames of a recorded run through the same vision and control configuration and
    /// compare the commands with the recorded ones.
    Replay(ReplayArgs),
    /// Run a configured tracker (blobs, moving-edge line) over an image topic of an MCAP
    /// recording.
    Track(TrackArgs),
    /// Run a scenario's control loop against a real or fake robot controller (KUKA RSI,
    /// Yaskawa MotoROS) through the drivers and the safety layer.
    Run(RunArgs),
    /// Measure the RSI driver's reply time to the fake controller's 4 ms telegrams.
    RsiTiming(RsiTimingArgs),
    /// Camera calibration: intrinsics, stereo pair, hand-eye (OpenCV calib3d).
    Calib(vservo::calib_cli::CalibArgs),
    /// Detect AprilTags in images; CSV image,id,u0,v0,...,u3,v3.
    DetectTags(vservo::detect_tags::DetectTagsArgs),
    /// List the live cameras both backends find (Aravis GenICam devices, V4L2 devices for
    /// OpenCV) with the spec that opens each.
    Cameras(CamerasArgs),
    /// Capture frames from a live camera, check ids and timestamps, optionally record them.
    Capture(CaptureArgs),
}

#[derive(Args)]
struct CamerasArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Settings of a live camera (missing: the camera's own values).
#[derive(Args, Clone, Default)]
struct LiveCameraArgs {
    /// GenICam pixel format (Mono8, Mono16, BayerRG8, BayerBG8, BayerGB8, BayerGR8, RGB8).
    #[arg(long)]
    pixel_format: Option<String>,
    /// Exposure time, microseconds.
    #[arg(long)]
    exposure_us: Option<f64>,
    /// Gain (the camera's unit, usually dB).
    #[arg(long, allow_hyphen_values = true)]
    gain: Option<f64>,
    /// Frame rate, Hz.
    #[arg(long)]
    fps: Option<f64>,
    /// Region of interest X,Y,W,H, pixels.
    #[arg(long)]
    roi: Option<String>,
    /// Longest wait for a frame before the camera counts as failed, ms.
    #[arg(long, default_value_t = 2000)]
    frame_timeout_ms: u64,
    /// Acquisition buffers (each of the camera's payload size).
    #[arg(long, default_value_t = 8)]
    buffers: usize,
}

impl LiveCameraArgs {
    fn settings(&self) -> Result<vservo_datasets::live::CameraSettings> {
        let roi = match &self.roi {
            None => None,
            Some(r) => {
                let v: Vec<u32> = r
                    .split(',')
                    .map(|x| x.trim().parse::<u32>())
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| anyhow::anyhow!("--roi {r}: expected X,Y,W,H (pixels)"))?;
                let [x, y, w, h] = v[..] else {
                    anyhow::bail!("--roi {r}: expected X,Y,W,H (pixels)");
                };
                Some([x, y, w, h])
            }
        };
        let s = vservo_datasets::live::CameraSettings {
            pixel_format: self.pixel_format.clone(),
            exposure_us: self.exposure_us,
            gain: self.gain,
            frame_rate_hz: self.fps,
            roi,
            buffers: self.buffers,
            frame_timeout_ms: self.frame_timeout_ms,
        };
        s.validate()?;
        Ok(s)
    }
}

#[derive(Args)]
struct CaptureArgs {
    /// aravis:<id | serial=S | address=A> or opencv:<index | path | gst:pipeline>.
    #[arg(long)]
    camera: String,
    /// Frames to capture.
    #[arg(long)]
    frames: usize,
    /// Record the frames (and per-frame metrics) to this MCAP file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    live: LiveCameraArgs,
}

#[derive(Args)]
struct RunArgs {
    /// Built-in scenario (`pre-align`, `plug-socket`) or a scenario file (JSON).
    scenario: String,
    /// sim, rsi://HOST:PORT (PORT and PORT+1 for the two arms), motoros://HOST[:PORT],
    /// fake-rsi or fake-motoros (in-process fake controllers on loopback).
    #[arg(long)]
    robot: String,
    /// Run folder; default: a new folder under runs/.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of the start poses and of the image noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Safety limits (JSON, fields of SafetyConfig; missing keys keep their defaults).
    #[arg(long)]
    safety: Option<PathBuf>,
    /// Real-time loop: the robot keeps moving between frames (default: each frame's command
    /// is executed for one camera period, then the loop waits for rest).
    #[arg(long)]
    no_settle: bool,
    /// Record the run as MCAP to this file (default: run.mcap in the run folder).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Do not write run.mcap.
    #[arg(long)]
    no_record: bool,
    /// How recorded frames are stored: raw (bit-exact), png (lossless) or jpeg (lossy).
    #[arg(long, value_enum, default_value_t = FramesArg::Raw)]
    frames: FramesArg,
}

#[derive(Args)]
struct RsiTimingArgs {
    /// Telegrams to answer.
    #[arg(long, default_value_t = 10_000)]
    cycles: usize,
}

#[derive(Args)]
struct InfoArgs {
    /// The MCAP file.
    file: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum DemoName {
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
struct DemoArgs {
    /// Which demo.
    demo: DemoName,
    /// Built-in scenario (`pre-align`, `plug-socket`) or a scenario file (JSON); default:
    /// `pre-align` (see --print-scenario).
    #[arg(long)]
    scenario: Option<String>,
    /// Servo straight to the final features, without visual path planning.
    #[arg(long)]
    no_planning: bool,
    /// Run folder; default: a new folder under runs/.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of the start poses and of the image noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of Monte-Carlo trials (seeds seed, seed+1, ...). With `plug-socket` the trials
    /// keep the magnitudes of the paper's initial error and draw its directions at random.
    #[arg(long, default_value_t = 1)]
    trials: usize,
    /// Camera file (ROS camera_info YAML) with the head camera's intrinsics and distortion.
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Print the scenario as JSON and exit.
    #[arg(long)]
    print_scenario: bool,
    /// Record the run as MCAP to this file (default: run.mcap in the run folder; with --trials,
    /// the first trial; plug-socket / cup-lid record single runs only).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Do not write run.mcap.
    #[arg(long)]
    no_record: bool,
    /// plug-socket: run this one seed with the Monte-Carlo perturbations of --trials (random
    /// error directions, 0.5 px measurement noise, calibration errors), e.g. to look at a
    /// failed trial.
    #[arg(long)]
    perturbed: bool,
    /// How recorded frames are stored: raw (bit-exact), png (lossless) or jpeg (lossy).
    #[arg(long, value_enum, default_value_t = FramesArg::Raw)]
    frames: FramesArg,
}

#[derive(Clone, Copy, ValueEnum)]
enum FramesArg {
    /// sensor_msgs/msg/Image, raw pixels.
    Raw,
    /// sensor_msgs/msg/CompressedImage, PNG.
    Png,
    /// sensor_msgs/msg/CompressedImage, JPEG (quality 90).
    Jpeg,
}

#[derive(Args)]
struct TrackArgs {
    /// The MCAP recording.
    #[arg(long, required_unless_present = "camera", conflicts_with = "camera")]
    mcap: Option<PathBuf>,
    /// Track live from this camera instead: aravis:<id | serial=S | address=A> or
    /// opencv:<index | path | gst:pipeline> (prints latency p50/p99 and drops at the end).
    #[arg(long)]
    camera: Option<String>,
    /// With --camera: stop after this many processed frames (default: until Ctrl-C or the end
    /// of the source).
    #[arg(long, requires = "camera")]
    frames: Option<u64>,
    /// With --camera: record frames, annotations and per-frame metrics to this MCAP file.
    #[arg(long, requires = "camera")]
    record: Option<PathBuf>,
    #[command(flatten)]
    live: LiveCameraArgs,
    /// Image topic (default: the recording's only image topic).
    #[arg(long)]
    topic: Option<String>,
    /// Tracker file (TOML): `kind = "blobs"` with `seeds`, or `kind = "line"` with `init`.
    #[arg(long)]
    config: PathBuf,
    /// Output CSV (blobs: frame,stamp_ns,index,u,v,area,status; line:
    /// frame,stamp_ns,a,b,c,rho,theta,sites,status); required with --mcap.
    #[arg(long, required_unless_present = "camera")]
    out: Option<PathBuf>,
    /// Also write the frames and foxglove.ImageAnnotations of the tracked features here.
    #[arg(long)]
    annotate: Option<PathBuf>,
}

#[derive(Args)]
struct ReplayArgs {
    /// A run recording (run.mcap of `vservo demo pre-align`).
    file: PathBuf,
}

#[derive(Args)]
struct TrackBlobsArgs {
    /// printf-like pattern of the images, e.g. 'dir/image.%04d.pgm'.
    #[arg(long)]
    images: String,
    /// Seed pixel U,V of a blob in the first frame (repeat for several blobs).
    #[arg(long = "seed", required = true)]
    seeds: Vec<String>,
    /// Output CSV (frame,index,u,v,area,status).
    #[arg(long)]
    out: PathBuf,
    /// Grey threshold (0-255).
    #[arg(long, default_value_t = 150)]
    threshold: u8,
    /// Blobs are darker than the background.
    #[arg(long)]
    dark: bool,
    /// Smallest blob area, pixels.
    #[arg(long)]
    min_area: Option<f64>,
    /// Largest blob area, pixels.
    #[arg(long)]
    max_area: Option<f64>,
}

#[derive(Args)]
struct TrackLineArgs {
    /// printf-like pattern of the images, e.g. 'dir/image.%04d.pgm'.
    #[arg(long)]
    images: String,
    /// Two points U1,V1,U2,V2 (pixels) on the edge in the first frame.
    #[arg(long, allow_hyphen_values = true)]
    init: String,
    /// Output CSV (frame,a,b,c,rho,theta,sites,status).
    #[arg(long)]
    out: PathBuf,
    /// Moving-edge parameters (TOML, fields of MeParams; missing keys keep their defaults).
    #[arg(long)]
    params: Option<PathBuf>,
}

/// The recording of a demo: `--record FILE` (default `run.mcap` in the run folder) unless
/// `--no-record`, frames as `--frames`.
fn demo_record_options(
    a: &DemoArgs,
    out: &std::path::Path,
) -> Option<vservo::record::RecordOptions> {
    (!a.no_record).then(|| vservo::record::RecordOptions {
        path: a.record.clone().unwrap_or_else(|| out.join("run.mcap")),
        frames: frame_compression(a.frames),
    })
}

fn frame_compression(f: FramesArg) -> vservo_datasets::mcap::FrameCompression {
    match f {
        FramesArg::Raw => vservo_datasets::mcap::FrameCompression::Raw,
        FramesArg::Png => vservo_datasets::mcap::FrameCompression::Png,
        FramesArg::Jpeg => vservo_datasets::mcap::FrameCompression::Jpeg,
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Calib(a) => vservo::calib_cli::run_cli(a),
        Command::DetectTags(a) => vservo::detect_tags::run_cli(a),
        Command::Demo(a) if matches!(a.demo, DemoName::PegInHole) => {
            let scenario = match &a.scenario {
                Some(p) => vservo::peg_in_hole::PegInHoleScenario::load(std::path::Path::new(p))?,
                None => vservo::peg_in_hole::PegInHoleScenario::default(),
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
            let record = demo_record_options(&a, &out);
            let s = vservo::peg_in_hole::demo_peg_in_hole_recorded(
                &scenario,
                &out,
                a.seed,
                a.trials,
                record.as_ref(),
            )?;
            if let Some(r) = &record {
                println!("recording: {}", r.path.display());
            }
            println!(
                "{}: trials={} adaptive: converged={}/{} inserted={}/{} min_clearance={:.3}mm | ibvs (coarse calibration): converged={}/{} inserted={}/{} min_clearance={:.3}mm | first trial status={}",
                s.scenario, s.trials,
                s.adaptive.converged, s.adaptive.trials, s.adaptive.inserted, s.adaptive.trials, s.adaptive.min_clearance_mm,
                s.ibvs.converged, s.ibvs.trials, s.ibvs.inserted, s.ibvs.trials, s.ibvs.min_clearance_mm,
                s.status
            );
            println!("run folder: {}", out.display());
            Ok(())
        }
        Command::Demo(a) if matches!(a.demo, DemoName::PlugSocket | DemoName::CupLid) => {
            let demo_name = if matches!(a.demo, DemoName::CupLid) {
                "cup-lid"
            } else {
                "plug-socket"
            };
            let scenario = vservo::full_task::FullTaskScenario::by_name_or_file(
                a.scenario.as_deref().unwrap_or(demo_name),
            )?;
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
            if a.trials > 1 {
                if a.record.is_some() {
                    anyhow::bail!("demo {demo_name} --trials N is not recorded; record one trial with --perturbed --seed S --record FILE");
                }
                let spec = vservo::full_task_trials::RobustnessSpec::default();
                let s =
                    vservo::full_task_trials::run_trials(&scenario, &spec, &out, a.seed, a.trials)?;
                println!(
                    "{}: trials={} success={}/{} ({:.1} %) within 5 mm / 2 deg | median final error {:.3} mm / {:.3} deg | worst {:.3} mm / {:.3} deg | median time to converge {:.2} s | noise {} px, intrinsics +-{:.0} %, camera poses +-{} mm / {} deg",
                    s.scenario, s.trials, s.successes, s.trials, 100.0 * s.success_rate,
                    s.median_position_error_mm, s.median_orientation_error_deg,
                    s.worst_position_error_mm, s.worst_orientation_error_deg,
                    s.median_time_to_converge_s, spec.measurement_noise_px,
                    100.0 * spec.calibration_error.intrinsics_fraction,
                    spec.calibration_error.position_mm, spec.calibration_error.orientation_deg
                );
                for (class, n) in &s.failures {
                    println!("  failed {n}x: {class}");
                }
                println!("run folder: {}", out.display());
                return Ok(());
            }
            let scenario = if a.perturbed {
                vservo::full_task_trials::trial_scenario(
                    &scenario,
                    &vservo::full_task_trials::RobustnessSpec::default(),
                )
            } else {
                scenario
            };
            let bar = indicatif::ProgressBar::new(
                (scenario.step1.control.max_steps + scenario.max_steps) as u64,
            )
            .with_prefix(demo_name);
            let record = demo_record_options(&a, &out);
            let outcome = vservo::full_task::run_full_task_recorded(
                &scenario,
                a.seed,
                Some(&bar),
                record.as_ref(),
            )?;
            bar.finish_and_clear();
            if let Some(r) = &record {
                println!("recording: {}", r.path.display());
            }
            let s = vservo::full_task::write_full_task_folder(&out, &scenario, a.seed, &outcome)?;
            println!(
                "{}: converged={} steps={} sim_time={:.2}s position_error_mm=[{:.3}, {:.3}, {:.3}] orientation_error_deg=[{:.3}, {:.3}, {:.3}] switches={:?} status={}",
                s.scenario, s.converged, s.steps, s.sim_time_s,
                s.final_position_error_mm[0], s.final_position_error_mm[1], s.final_position_error_mm[2],
                s.final_orientation_error_deg[0], s.final_orientation_error_deg[1], s.final_orientation_error_deg[2],
                s.switches, s.status
            );
            println!("run folder: {}", out.display());
            Ok(())
        }
        Command::Demo(a) => {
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
            let record = (!a.no_record).then(|| vservo::record::RecordOptions {
                path: a.record.clone().unwrap_or_else(|| out.join("run.mcap")),
                frames: match a.frames {
                    FramesArg::Raw => vservo_datasets::mcap::FrameCompression::Raw,
                    FramesArg::Png => vservo_datasets::mcap::FrameCompression::Png,
                    FramesArg::Jpeg => vservo_datasets::mcap::FrameCompression::Jpeg,
                },
            });
            let s =
                demo::demo_pre_align_recorded(&scenario, &out, a.seed, a.trials, record.as_ref())?;
            if let Some(r) = &record {
                println!("recording: {}", r.path.display());
            }
            println!(
                "{}: converged={} steps={} sim_time={:.2}s feature_error={:.3}px position_error_mm=[{:.3}, {:.3}, {:.3}] orientation_error_deg=[{:.3}, {:.3}, {:.3}] status={}",
                s.scenario,
                s.converged,
                s.steps,
                s.sim_time_s,
                s.final_feature_error_px,
                s.final_position_error_mm[0],
                s.final_position_error_mm[1],
                s.final_position_error_mm[2],
                s.final_orientation_error_deg[0],
                s.final_orientation_error_deg[1],
                s.final_orientation_error_deg[2],
                s.status
            );
            if let Some(u) = &s.unplanned {
                println!(
                    "without planning: converged={} steps={} min_border_margin={:.1}px status={}",
                    u.converged, u.steps, u.min_border_margin_px, u.status
                );
            }
            println!("run folder: {}", out.display());
            Ok(())
        }
        Command::Track(a) if a.camera.is_some() => {
            let config = vservo::track_mcap::load_config(&a.config)?;
            if a.topic.is_some() || a.annotate.is_some() {
                anyhow::bail!("track --camera takes --record instead of --topic / --annotate");
            }
            let settings = a.live.settings()?;
            let interrupt = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = std::sync::Arc::clone(&interrupt);
            let _ =
                ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst));
            let outputs = vservo::track_live::TrackLiveOutputs {
                csv: a.out.clone(),
                record: a.record.clone(),
            };
            let report = vservo::track_live::track_live(
                a.camera.as_deref().unwrap_or_default(),
                &settings,
                &config,
                a.frames,
                &outputs,
                Some(interrupt),
            )
            .context("track --camera")?;
            println!("{}", report.lines());
            vservo::track_live::report_result(&report)
        }
        Command::Track(a) => {
            let config = vservo::track_mcap::load_config(&a.config)?;
            let (Some(mcap), Some(out)) = (a.mcap.as_ref(), a.out.as_ref()) else {
                anyhow::bail!("track needs --mcap and --out (or --camera)");
            };
            let stats = vservo::track_mcap::track_mcap(
                mcap,
                a.topic.as_deref(),
                &config,
                out,
                a.annotate.as_deref(),
                true,
            )
            .context("track")?;
            println!(
                "{} frames, {} lost -> {}",
                stats.frames,
                stats.lost,
                out.display()
            );
            Ok(())
        }
        Command::Cameras(a) => {
            let list = vservo_datasets::live::list_cameras();
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&vservo::cameras::cameras_json(&list))?
                );
            } else {
                print!("{}", vservo::cameras::format_cameras(&list));
            }
            Ok(())
        }
        Command::Capture(a) => {
            let settings = a.live.settings()?;
            let r =
                vservo::capture::capture(&a.camera, &settings, a.frames, a.out.as_deref(), !a.json)
                    .context("capture")?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                println!("{}", r.line());
                if let Some(p) = &r.out {
                    println!("recording: {}", p.display());
                }
            }
            Ok(())
        }
        Command::Replay(a) => {
            let r = vservo::replay::replay(&a.file, true)?;
            if !r.setup_frames_identical {
                println!("note: the frames rendered at set-up differ from the recorded ones (lossy frames?)");
            }
            match &r.first_difference {
                None => {
                    println!(
                        "identical: {} steps, {} joint velocities compared bit for bit",
                        r.steps, r.values_compared
                    );
                    Ok(())
                }
                Some(d) => {
                    println!("first difference: {d}");
                    std::process::exit(2);
                }
            }
        }
        Command::Info(a) => {
            let i = vservo::mcap_info::info(&a.file)?;
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&vservo::mcap_info::info_json(&i))?
                );
            } else {
                print!("{}", vservo::mcap_info::format_info(&a.file, &i));
            }
            Ok(())
        }
        Command::Run(a) => vservo::run::cli_run(
            &a.scenario,
            &a.robot,
            a.out.as_deref(),
            a.seed,
            a.safety.as_deref(),
            !a.no_settle,
            // An empty path: run.mcap in the run folder (chosen by cli_run).
            (!a.no_record).then(|| vservo::record::RecordOptions {
                path: a.record.clone().unwrap_or_default(),
                frames: frame_compression(a.frames),
            }),
        ),
        Command::RsiTiming(a) => vservo::run::cli_rsi_timing(a.cycles),
        Command::TrackLine(a) => {
            let init = track_line::parse_init(&a.init)?;
            let params = match &a.params {
                Some(p) => track_line::load_params(p)?,
                None => vservo_vision::MeParams::default(),
            };
            let stats = track_line::track_line(&a.images, init, &params, &a.out, true)
                .context("track-line")?;
            println!(
                "{} frames, {} lost -> {}",
                stats.frames,
                stats.lost,
                a.out.display()
            );
            Ok(())
        }
        Command::TrackBlobs(a) => {
            let seeds = a
                .seeds
                .iter()
                .map(|s| track_blobs::parse_seed(s))
                .collect::<Result<Vec<_>>>()?;
            let mut params = BlobParams::white_dots();
            params.kind = BlobKind::Gray {
                threshold: a.threshold,
                polarity: if a.dark {
                    Polarity::Dark
                } else {
                    Polarity::Bright
                },
            };
            if let Some(v) = a.min_area {
                params.min_area_px = v;
            }
            if let Some(v) = a.max_area {
                params.max_area_px = v;
            }
            let stats = track_blobs::track_blobs(&a.images, &seeds, &params, &a.out, true)
                .context("track-blobs")?;
            println!(
                "{} frames, {} blobs, {} lost (frame, blob) pairs -> {}",
                stats.frames,
                seeds.len(),
                stats.lost,
                a.out.display()
            );
            Ok(())
        }
    }
}

fn main() {
    if let Err(e) = run() {
        // One line: the chain of contexts joined.
        let msg = format!("{e:#}").replace('\n', " ");
        eprintln!("error: {msg}");
        std::process::exit(1);
    }
}
