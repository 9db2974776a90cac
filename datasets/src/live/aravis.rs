//! GenICam cameras (GigE Vision, USB3 Vision) through Aravis 0.8 (feature `aravis`).
//!
//! [`list_aravis`] discovers devices; [`AravisCamera::open`] opens one by id, serial or address,
//! applies the [`CameraSettings`] (pixel format, exposure, gain, frame rate, region of
//! interest), allocates a pool of `buffers` buffers of the camera's payload size and starts a
//! continuous acquisition. Each [`LiveSource::next_live`] pops a buffer (waiting at most the
//! frame timeout), converts it ([`super::pixel::convert`]), gives the buffer back to the pool and
//! returns the frame stamped with the camera's hardware timestamp. Incomplete buffers are
//! counted and skipped; gaps in the frame ids are counted as dropped frames.

use super::metrics::CaptureCounters;
use super::pipeline::{host_now_ns, LiveFrame, LiveSource};
use super::pixel::{convert, encoding_of, pfnc_name, unsupported};
use super::{CameraSettings, DeviceInfo};
use crate::error::{DatasetsError, Result};
use crate::source::FrameSource;
use aravis::prelude::*;
use std::ffi::CStr;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use vservo_vision::Frame;

/// Aravis's device list is global state: one discovery at a time.
static DISCOVERY: Mutex<()> = Mutex::new(());

fn text(p: *const std::os::raw::c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    // SAFETY: Aravis returns NUL-terminated strings owned by its device list, valid until the
    // next update of the list, which DISCOVERY prevents while we copy them.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// The GenICam devices Aravis finds (GigE Vision by broadcast on every interface, loopback
/// included; USB3 Vision on the USB bus).
pub fn list_aravis() -> Vec<DeviceInfo> {
    let _guard = DISCOVERY.lock().unwrap_or_else(|p| p.into_inner());
    // SAFETY: plain C calls on Aravis's global device list, serialised by DISCOVERY; every
    // index is below the count returned just before.
    unsafe {
        aravis_sys::arv_update_device_list();
        let n = aravis_sys::arv_get_n_devices();
        (0..n)
            .map(|i| DeviceInfo {
                backend: "aravis".into(),
                id: text(aravis_sys::arv_get_device_id(i)),
                vendor: text(aravis_sys::arv_get_device_vendor(i)),
                model: text(aravis_sys::arv_get_device_model(i)),
                serial: text(aravis_sys::arv_get_device_serial_nbr(i)),
                address: text(aravis_sys::arv_get_device_address(i)),
                protocol: text(aravis_sys::arv_get_device_protocol(i)),
            })
            .collect()
    }
}

/// How to pick an Aravis camera.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AravisSelector {
    /// Whatever matches first: the device id, then the serial number, then the address.
    Any(String),
    /// The device id (`Aravis-Fake-GV01`, `Basler-21234567`).
    Id(String),
    /// The serial number.
    Serial(String),
    /// The address (IP address of a GigE camera, bus address of a USB one).
    Address(String),
}

impl AravisSelector {
    /// `id=X`, `serial=X`, `address=X` or a bare `X` (any of them).
    pub fn parse(s: &str) -> Self {
        if let Some(v) = s.strip_prefix("id=") {
            Self::Id(v.into())
        } else if let Some(v) = s.strip_prefix("serial=") {
            Self::Serial(v.into())
        } else if let Some(v) = s.strip_prefix("address=") {
            Self::Address(v.into())
        } else {
            Self::Any(s.into())
        }
    }

    /// The first device of `found` it selects.
    pub fn pick<'a>(&self, found: &'a [DeviceInfo]) -> Option<&'a DeviceInfo> {
        let by = |f: &dyn Fn(&DeviceInfo) -> bool| found.iter().find(|d| f(d));
        match self {
            Self::Id(v) => by(&|d| d.id == *v),
            Self::Serial(v) => by(&|d| d.serial == *v),
            Self::Address(v) => by(&|d| d.address == *v),
            Self::Any(v) => by(&|d| d.id == *v)
                .or_else(|| by(&|d| d.serial == *v))
                .or_else(|| by(&|d| d.address == *v)),
        }
    }

    fn describe(&self) -> String {
        match self {
            Self::Any(v) | Self::Id(v) => v.clone(),
            Self::Serial(v) => format!("serial={v}"),
            Self::Address(v) => format!("address={v}"),
        }
    }
}

/// GigE Vision block ids are 16 bits in GVSP 1.x and skip 0; USB3 Vision and extended-id GigE
/// cameras give 64 bits. This turns them into one strictly increasing sequence and counts the
/// frames missing in between.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameIdUnwrapper {
    last_raw: Option<u64>,
    unwrapped: u64,
}

impl FrameIdUnwrapper {
    /// The unwrapped id of `raw` and how many ids were skipped since the previous frame.
    pub fn next(&mut self, raw: u64) -> (u64, u64) {
        let Some(last) = self.last_raw else {
            self.last_raw = Some(raw);
            self.unwrapped = raw;
            return (raw, 0);
        };
        self.last_raw = Some(raw);
        let step = Self::raw_step(last, raw);
        // A repeated or backwards id (camera restarted): keep increasing by one.
        let step = if step == 0 || step > 1 << 62 { 1 } else { step };
        self.unwrapped += step;
        (self.unwrapped, step - 1)
    }

    /// Whether `raw`, the id of a buffer that failed (incomplete, aborted, timed out), can be
    /// trusted: a failed buffer may carry no id (0) or a stale one, which would look like a wrap
    /// of the 16-bit counter and add 65536 to every later id. Trusted: ids strictly ahead of the
    /// last one by less than half the 16-bit range.
    pub fn plausible_next(&self, raw: u64) -> bool {
        match self.last_raw {
            None => raw != 0,
            Some(last) => raw != 0 && (1..0x8000).contains(&Self::raw_step(last, raw)),
        }
    }

    /// Ids from `last` to `raw`: modulo 2^16 (skipping 0) for 16-bit block ids, plain otherwise.
    fn raw_step(last: u64, raw: u64) -> u64 {
        if last <= 0xffff && raw <= 0xffff {
            let mut d = raw.wrapping_sub(last) & 0xffff;
            if raw < last && d > 0 {
                d -= 1; // 0 is not a valid 16-bit block id
            }
            d
        } else {
            raw.wrapping_sub(last)
        }
    }
}

/// An open, acquiring Aravis camera.
pub struct AravisCamera {
    id: String,
    info: DeviceInfo,
    camera: aravis::Camera,
    stream: aravis::Stream,
    timeout: Duration,
    ids: FrameIdUnwrapper,
    counters: CaptureCounters,
    acquiring: bool,
}

fn gerr(id: &str, what: &str) -> impl Fn(aravis::glib::Error) -> DatasetsError {
    let (id, what) = (id.to_string(), what.to_string());
    move |e| DatasetsError::Live {
        camera: id.clone(),
        problem: format!("{what}: {}", e.message()),
    }
}

fn live_err(camera: &str, problem: impl Into<String>) -> DatasetsError {
    DatasetsError::Live {
        camera: camera.into(),
        problem: problem.into(),
    }
}

impl AravisCamera {
    /// Find the camera `selector` names, configure it with `settings` and start acquiring. A
    /// camera that is not found is an error listing the ids that were.
    pub fn open(selector: &AravisSelector, settings: &CameraSettings) -> Result<Self> {
        settings.validate()?;
        // Discovery first (about 1 s for GigE Vision): opening a GigE camera by id without it
        // (which Aravis allows, and which is faster) gave a camera that never streamed to a new
        // process on loopback.
        let found = list_aravis();
        let Some(info) = selector.pick(&found).cloned() else {
            let list = if found.is_empty() {
                "none".to_string()
            } else {
                found
                    .iter()
                    .map(|d| format!("{} (serial {}, {})", d.id, d.serial, d.address))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            return Err(live_err(
                &format!("aravis:{}", selector.describe()),
                format!("not found (found: {list})"),
            ));
        };
        let camera = aravis::Camera::new(Some(&info.id)).map_err(gerr(&info.id, "cannot open"))?;
        let id = info.id.clone();
        if let Some(pf) = &settings.pixel_format {
            if encoding_of(pf).is_none() {
                return Err(unsupported(&id, pf));
            }
            let offered: Vec<String> = camera
                .dup_available_pixel_formats_as_strings()
                .map_err(gerr(&id, "pixel formats"))?
                .iter()
                .map(|s| s.to_string())
                .collect();
            if !offered.iter().any(|o| o == pf) {
                return Err(live_err(
                    &id,
                    format!(
                        "pixel format `{pf}` is not offered (offered: {})",
                        offered.join(", ")
                    ),
                ));
            }
            camera
                .set_pixel_format_from_string(pf)
                .map_err(gerr(&id, &format!("set pixel format {pf}")))?;
        }
        if let Some([x, y, w, h]) = settings.roi {
            camera
                .set_region(x as i32, y as i32, w as i32, h as i32)
                .map_err(gerr(&id, &format!("set region {x},{y},{w},{h}")))?;
            let got = camera.region().map_err(gerr(&id, "region"))?;
            if got != (x as i32, y as i32, w as i32, h as i32) {
                return Err(live_err(
                    &id,
                    format!("region {x},{y},{w}x{h} was set to {got:?} (increments or bounds)"),
                ));
            }
        }
        if let Some(us) = settings.exposure_us {
            camera
                .set_exposure_time(us)
                .map_err(gerr(&id, &format!("set exposure {us} us")))?;
        }
        if let Some(g) = settings.gain {
            camera
                .set_gain(g)
                .map_err(gerr(&id, &format!("set gain {g}")))?;
        }
        if let Some(hz) = settings.frame_rate_hz {
            let (lo, hi) = camera
                .frame_rate_bounds()
                .map_err(gerr(&id, "frame rate bounds"))?;
            if hz < lo || hz > hi {
                return Err(live_err(
                    &id,
                    format!("frame rate {hz} Hz is outside [{lo}, {hi}] Hz"),
                ));
            }
            camera
                .set_frame_rate(hz)
                .map_err(gerr(&id, &format!("set frame rate {hz} Hz")))?;
        }
        // The format the camera will send must be one the pipeline can convert.
        let current = camera
            .pixel_format_as_string()
            .map_err(gerr(&id, "pixel format"))?
            .to_string();
        if encoding_of(&current).is_none() {
            return Err(unsupported(&id, &current));
        }
        camera
            .set_acquisition_mode(aravis::AcquisitionMode::Continuous)
            .map_err(gerr(&id, "set continuous acquisition"))?;
        let payload = camera.payload().map_err(gerr(&id, "payload size"))? as usize;
        if payload == 0 {
            return Err(live_err(&id, "payload size is 0"));
        }
        let stream = camera
            .create_stream()
            .map_err(gerr(&id, "cannot create the stream"))?;
        // GigE Vision: a receive buffer of a whole frame (Aravis' `auto`; the kernel caps it at
        // `net.core.rmem_max`). With the default (the kernel's 208 KiB) a frame bigger than that
        // must be drained while it arrives, and a late receive thread loses packets.
        if let Some(gv) = aravis::glib::prelude::Cast::downcast_ref::<aravis::GvStream>(&stream) {
            gv.set_socket_buffer(aravis::GvStreamSocketBuffer::Auto);
        }
        for _ in 0..settings.buffers {
            stream.push_buffer(aravis::Buffer::new_allocate(payload));
        }
        camera
            .start_acquisition()
            .map_err(gerr(&id, "cannot start acquisition"))?;
        Ok(Self {
            id,
            info,
            camera,
            stream,
            timeout: Duration::from_millis(settings.frame_timeout_ms),
            ids: FrameIdUnwrapper::default(),
            counters: CaptureCounters::default(),
            acquiring: true,
        })
    }

    /// What discovery said about the camera.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// The pixel format the camera is set to (GenICam name).
    pub fn pixel_format(&self) -> Result<String> {
        Ok(self
            .camera
            .pixel_format_as_string()
            .map_err(gerr(&self.id, "pixel format"))?
            .to_string())
    }

    /// The frame rate the camera is set to, Hz.
    pub fn frame_rate_hz(&self) -> Result<f64> {
        self.camera
            .frame_rate()
            .map_err(gerr(&self.id, "frame rate"))
    }

    /// The exposure time the camera is set to, microseconds.
    pub fn exposure_us(&self) -> Result<f64> {
        self.camera
            .exposure_time()
            .map_err(gerr(&self.id, "exposure time"))
    }

    /// The gain the camera is set to.
    pub fn gain(&self) -> Result<f64> {
        self.camera.gain().map_err(gerr(&self.id, "gain"))
    }

    /// Stop acquiring (also done on drop).
    pub fn stop(&mut self) {
        if self.acquiring {
            let _ = self.camera.stop_acquisition();
            self.acquiring = false;
        }
    }

    fn frame_of(&mut self, b: &aravis::Buffer) -> Result<LiveFrame> {
        let code = b.image_pixel_format().raw();
        let format = pfnc_name(code)
            .map(str::to_string)
            .unwrap_or_else(|| format!("0x{code:08x}"));
        let (w, h) = (b.image_width(), b.image_height());
        if w <= 0 || h <= 0 {
            return Err(live_err(&self.id, format!("buffer of {w}x{h} pixels")));
        }
        let bpp =
            super::pixel::bytes_per_pixel(&format).ok_or_else(|| unsupported(&self.id, &format))?;
        let (pad_x, _) = b.image_padding();
        let step = w as usize * bpp + pad_x.max(0) as usize;
        let (ptr, len) = b.data();
        let need = step * (h as usize - 1) + w as usize * bpp;
        if ptr.is_null() || len < need {
            return Err(live_err(
                &self.id,
                format!("{format} buffer of {len} bytes is smaller than {w}x{h} ({need} bytes)"),
            ));
        }
        let full = (step * h as usize).min(len);
        // SAFETY: `ptr` and `len` describe the buffer's allocation (Aravis owns it until the
        // buffer is pushed back, which happens after this slice is dropped); `full <= len`.
        let data = unsafe { std::slice::from_raw_parts(ptr as *const u8, full) };
        let image = convert(&self.id, &format, w as u32, h as u32, step as u32, data)?;
        let (frame_id, skipped) = self.ids.next(b.frame_id());
        self.counters.dropped += skipped;
        let stamp = match b.timestamp() {
            0 => b.system_timestamp(),
            t => t,
        };
        let arrival = match b.system_timestamp() {
            0 => host_now_ns(),
            t => t,
        };
        Ok(LiveFrame {
            frame: Frame::new(stamp, self.id.clone(), image),
            frame_id,
            arrival_ns: arrival,
            pixel_format: format,
        })
    }
}

impl LiveSource for AravisCamera {
    fn name(&self) -> &str {
        &self.id
    }

    fn next_live(&mut self) -> Result<Option<LiveFrame>> {
        let start = Instant::now();
        loop {
            let left = self.timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Err(live_err(
                    &self.id,
                    format!(
                        "no complete frame for {:.1} s ({} incomplete; camera disconnected or stopped?)",
                        self.timeout.as_secs_f64(),
                        self.counters.incomplete
                    ),
                ));
            }
            let Some(b) = self.stream.timeout_pop_buffer(left.as_micros() as u64) else {
                continue;
            };
            if b.status() != aravis::BufferStatus::Success {
                // When its id is plausible it is counted as incomplete, not again as a gap;
                // otherwise (no id, a stale one) its slot shows up as a gap at the next frame.
                if self.ids.plausible_next(b.frame_id()) {
                    let (_, skipped) = self.ids.next(b.frame_id());
                    self.counters.dropped += skipped;
                }
                self.counters.incomplete += 1;
                self.stream.push_buffer(b);
                continue;
            }
            let r = self.frame_of(&b);
            self.stream.push_buffer(b);
            let (_, _, underruns) = self.stream.statistics();
            self.counters.underruns = underruns;
            let f = r?;
            self.counters.frames += 1;
            return Ok(Some(f));
        }
    }

    fn counters(&self) -> CaptureCounters {
        self.counters
    }
}

impl FrameSource for AravisCamera {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        Ok(self.next_live()?.map(|f| f.frame))
    }
}

impl Drop for AravisCamera {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_buffers_without_a_plausible_id_do_not_wrap_the_ids() {
        let mut u = FrameIdUnwrapper::default();
        assert_eq!(u.next(150), (150, 0));
        // An incomplete buffer with no id (0) or a stale one is not fed to the unwrapper...
        assert!(!u.plausible_next(0));
        assert!(!u.plausible_next(140));
        assert!(!u.plausible_next(150));
        // ... one just ahead is.
        assert!(u.plausible_next(151));
        assert!(u.plausible_next(1000));
        // The next good frame then counts the failed one's slot as a gap, without a wrap.
        assert_eq!(u.next(152), (152, 1));
        // Across the 16-bit wrap (0 skipped).
        let mut w = FrameIdUnwrapper::default();
        w.next(0xfffe);
        assert!(w.plausible_next(0xffff) && w.plausible_next(1) && w.plausible_next(2));
        assert!(!w.plausible_next(0xfff0));
    }

    #[test]
    fn frame_ids_unwrap_16_bit_block_ids() {
        let mut u = FrameIdUnwrapper::default();
        assert_eq!(u.next(65533), (65533, 0));
        assert_eq!(u.next(65535), (65535, 1));
        // 65535 -> 1 is one step (0 is skipped), 1 -> 3 skips one.
        assert_eq!(u.next(1), (65536, 0));
        assert_eq!(u.next(3), (65538, 1));
        // Brute force over a long run with random gaps: the unwrapped ids are the positions in
        // the sequence 1..=65535, 1..=65535, ... of the raw ids.
        let mut u = FrameIdUnwrapper::default();
        let mut pos = 0u64;
        let mut last = 0u64;
        let mut state = 12345u64;
        for _ in 0..200_000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let gap = 1 + (state >> 60) % 3;
            pos += gap;
            let raw = (pos - 1) % 65535 + 1;
            let (id, skipped) = u.next(raw);
            if last != 0 {
                assert_eq!(id - last, gap);
                assert_eq!(skipped, gap - 1);
            }
            last = id;
        }
        // 64-bit ids pass through; repeats still increase.
        let mut u = FrameIdUnwrapper::default();
        assert_eq!(u.next(1 << 40), (1 << 40, 0));
        assert_eq!(u.next((1 << 40) + 5), ((1 << 40) + 5, 4));
        assert_eq!(u.next((1 << 40) + 5), ((1 << 40) + 6, 0));
    }

    #[test]
    fn selectors() {
        let d = |id: &str, serial: &str, address: &str| DeviceInfo {
            backend: "aravis".into(),
            id: id.into(),
            vendor: "v".into(),
            model: "m".into(),
            serial: serial.into(),
            address: address.into(),
            protocol: "GigEVision".into(),
        };
        let found = [d("A-1", "1", "10.0.0.1"), d("B-2", "2", "127.0.0.1")];
        assert_eq!(AravisSelector::parse("B-2").pick(&found).unwrap().id, "B-2");
        assert_eq!(AravisSelector::parse("2").pick(&found).unwrap().id, "B-2");
        assert_eq!(
            AravisSelector::parse("address=10.0.0.1")
                .pick(&found)
                .unwrap()
                .id,
            "A-1"
        );
        assert_eq!(
            AravisSelector::parse("serial=1").pick(&found).unwrap().id,
            "A-1"
        );
        assert!(AravisSelector::parse("id=1").pick(&found).is_none());
    }
}
