//! Arguments several commands share: live camera settings, recorded frame compression.

use anyhow::Result;
use clap::{Args, ValueEnum};

#[derive(Args, Clone, Default)]
pub struct LiveCameraArgs {
    /// GenICam pixel format (Mono8, Mono16, BayerRG8, BayerBG8, BayerGB8, BayerGR8, RGB8).
    #[arg(long)]
    pub pixel_format: Option<String>,
    /// Exposure time, microseconds.
    #[arg(long)]
    pub exposure_us: Option<f64>,
    /// Gain (the camera's unit, usually dB).
    #[arg(long, allow_hyphen_values = true)]
    pub gain: Option<f64>,
    /// Frame rate, Hz.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Region of interest X,Y,W,H, pixels.
    #[arg(long)]
    pub roi: Option<String>,
    /// Longest wait for a frame before the camera counts as failed, ms.
    #[arg(long, default_value_t = 2000)]
    pub frame_timeout_ms: u64,
    /// Acquisition buffers (each of the camera's payload size).
    #[arg(long, default_value_t = 8)]
    pub buffers: usize,
}

impl LiveCameraArgs {
    pub fn settings(&self) -> Result<vservo_datasets::live::CameraSettings> {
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

#[derive(Clone, Copy, ValueEnum)]
pub enum FramesArg {
    /// sensor_msgs/msg/Image, raw pixels.
    Raw,
    /// sensor_msgs/msg/CompressedImage, PNG.
    Png,
    /// sensor_msgs/msg/CompressedImage, JPEG (quality 90).
    Jpeg,
}

pub fn frame_compression(f: FramesArg) -> vservo_datasets::mcap::FrameCompression {
    match f {
        FramesArg::Raw => vservo_datasets::mcap::FrameCompression::Raw,
        FramesArg::Png => vservo_datasets::mcap::FrameCompression::Png,
        FramesArg::Jpeg => vservo_datasets::mcap::FrameCompression::Jpeg,
    }
}

/// The live view's flags (`demo`, `run`, `servo`, `track`, `replay`).
#[derive(Args, Clone, Default)]
pub struct LiveArgs {
    /// Serve a live view over the Foxglove WebSocket protocol (foxglove.sdk.v1) at HOST:PORT
    /// (default 127.0.0.1:8765; port 0 takes a free port). The address goes to stderr as
    /// `live: ws://HOST:PORT ...`; open it in Foxglove.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = crate::runtime::live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Live frames as JPEG of this quality (1-100) instead of raw pixels.
    #[arg(long, value_name = "QUALITY", requires = "live",
          value_parser = clap::value_parser!(u8).range(1..=100))]
    pub live_jpeg: Option<u8>,
    /// Before the first step, wait until N clients have subscribed to every channel (at the
    /// end, up to 10 s until they have disconnected).
    #[arg(long, value_name = "N", requires = "live", default_value_t = 0)]
    pub live_wait: usize,
    /// Steps the loop may queue for the live view before it drops them (counted).
    #[arg(long, value_name = "STEPS", requires = "live", default_value_t = 4)]
    pub live_queue: usize,
}

impl LiveArgs {
    /// Start the live view when `--live` is given, and say where on stderr.
    pub fn start(&self) -> Result<Option<crate::runtime::live::LiveLink>> {
        let Some(addr) = &self.live else {
            return Ok(None);
        };
        let link = crate::runtime::live::LiveLink::start(&crate::runtime::live::LiveOptions {
            addr: addr.clone(),
            jpeg_quality: self.live_jpeg,
            wait_clients: self.live_wait,
            queue_steps: self.live_queue,
        })?;
        eprintln!("{}", link.banner());
        Ok(Some(link))
    }
}

/// End a live view (if any) and print its `live:` line on stderr.
pub fn finish_live(live: Option<crate::runtime::live::LiveLink>) -> Result<()> {
    if let Some(l) = live {
        eprintln!("{}", l.finish()?);
    }
    Ok(())
}
