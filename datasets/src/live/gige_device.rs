//! A GigE Vision *device* in this process: Aravis' fake GigE Vision camera (`ArvGvFakeCamera`)
//! whose image content comes from a [`FrameFiller`] instead of Aravis' test pattern (feature
//! `aravis`).
//!
//! The device answers GVCP discovery and register access on UDP port 3956 of its interface and
//! streams GVSP to the client that takes control, exactly as the `arv-fake-gv-camera-0.8`
//! program does, so any GigE Vision client (Aravis, `vservo cameras`, `vservo capture`, the
//! Python `gi` binding) sees a real device. Its registers start at the size, pixel format and
//! frame rate of [`GigeDeviceConfig`]; a client may change them (ROI, pixel format, frame rate)
//! through GenICam, and each fill tells the filler what the registers say.
//!
//! Timing: Aravis' device thread wakes at multiples of the frame period on the host's real-time
//! clock and calls the filler. The filler may block (for example until a new image is ready): the
//! frame then leaves later and the next one waits for the next period, so the device's frame rate
//! drops instead of repeating an image. Whatever timestamp the filler returns is the one the
//! GVSP leader carries (nanoseconds; this module's callers use the Unix epoch, as Aravis does).
//! The device thread also answers control packets, so a filler should not block for much longer
//! than a frame period.

use std::ffi::c_void;
use std::net::UdpSocket;

use aravis::glib::translate::ToGlibPtr;
use aravis::{FakeCamera, GvFakeCamera};

use crate::error::{DatasetsError, Result};

// Register addresses of Aravis' fake camera (arvfakecamera.h of libaravis 0.8).
const REG_SENSOR_WIDTH: u32 = 0x11c;
const REG_SENSOR_HEIGHT: u32 = 0x118;
const REG_WIDTH: u32 = 0x100;
const REG_HEIGHT: u32 = 0x104;
const REG_X_OFFSET: u32 = 0x130;
const REG_Y_OFFSET: u32 = 0x134;
const REG_PIXEL_FORMAT: u32 = 0x128;
const REG_FRAME_PERIOD_US: u32 = 0x138;
const REG_ACQUISITION: u32 = 0x124;

/// The GigE Vision control port (GVCP).
pub const GVCP_PORT: u16 = 3956;

/// How a [`GigeDevice`] starts.
#[derive(Debug, Clone, PartialEq)]
pub struct GigeDeviceConfig {
    /// IPv4 address (or interface name) to listen on.
    pub interface: String,
    /// Serial number the device reports (its Aravis id is `Aravis-Fake-<serial>`).
    pub serial: String,
    /// Sensor and initial image width, pixels.
    pub width: u32,
    /// Sensor and initial image height, pixels.
    pub height: u32,
    /// Initial GenICam pixel format (`Mono8`, `BayerRG8`, ...).
    pub pixel_format: String,
    /// Initial frame rate, Hz.
    pub frame_rate_hz: f64,
}

/// What one fill asks for: the buffer and what the device's registers say it should hold.
pub struct FillRequest<'a> {
    /// GVSP frame id of this buffer (16 bit, 1..=65535, wrapping).
    pub frame_id: u64,
    /// Image width, pixels (register `Width`).
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// ROI offset in the sensor, pixels.
    pub x_offset: u32,
    /// ROI offset in the sensor, pixels.
    pub y_offset: u32,
    /// GenICam name of the pixel format (`None` when this module does not know the code).
    pub pixel_format: Option<&'static str>,
    /// Frame period the registers say (a client may have changed the frame rate), microseconds.
    pub frame_period_us: u32,
    /// The image bytes, `width × height × bytes per pixel`, row-major without padding.
    pub data: &'a mut [u8],
}

/// The image source of a [`GigeDevice`]; called on Aravis' device thread.
pub trait FrameFiller: Send + 'static {
    /// Fill `request.data` and return the frame's timestamp in nanoseconds (`None` keeps the
    /// device's own: the host time of the fill).
    fn fill(&mut self, request: FillRequest<'_>) -> Option<u64>;
}

/// The GenICam names and PFNC codes of the formats a fill can be asked for.
const FORMATS: &[(u32, &str, usize)] = &[
    (0x0108_0001, "Mono8", 1),
    (0x0110_0007, "Mono16", 2),
    (0x0108_0008, "BayerGR8", 1),
    (0x0108_0009, "BayerRG8", 1),
    (0x0108_000A, "BayerGB8", 1),
    (0x0108_000B, "BayerBG8", 1),
    (0x0218_0014, "RGB8", 3),
];

fn format_of(code: u32) -> Option<(&'static str, usize)> {
    FORMATS
        .iter()
        .find(|(c, _, _)| *c == code)
        .map(|(_, n, b)| (*n, *b))
}

fn code_of(name: &str) -> Option<u32> {
    FORMATS
        .iter()
        .find(|(_, n, _)| *n == name)
        .map(|(c, _, _)| *c)
}

/// The pixel formats a [`GigeDevice`] offers, for error messages.
pub fn device_pixel_formats() -> String {
    FORMATS
        .iter()
        .map(|(_, n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

struct Filler {
    inner: Box<dyn FrameFiller>,
    fake: *mut aravis_sys::ArvFakeCamera,
}

/// Aravis' fill callback: reads the registers, hands the buffer to the filler, stamps it.
unsafe extern "C" fn fill_trampoline(
    buffer: *mut aravis_sys::ArvBuffer,
    data: *mut c_void,
    _exposure_time_us: u32,
    _gain: u32,
    pixel_format: aravis_sys::ArvPixelFormat,
) {
    if buffer.is_null() || data.is_null() {
        return;
    }
    // SAFETY: `data` is the `Filler` this module registered; it outlives the device thread (the
    // thread is joined in `GigeDevice::drop` before the box is freed), and only that thread calls
    // the callback, under Aravis' fill mutex.
    let filler = &mut *(data as *mut Filler);
    let reg = |a: u32| {
        let mut v = 0u32;
        aravis_sys::arv_fake_camera_read_register(filler.fake, a, &mut v);
        v
    };
    let (w, h) = (reg(REG_WIDTH), reg(REG_HEIGHT));
    let (x0, y0) = (reg(REG_X_OFFSET), reg(REG_Y_OFFSET));
    let code = pixel_format;
    let known = format_of(code);
    let bpp = known.map(|k| k.1).unwrap_or(1);
    // The payload Aravis allocated for this buffer is `arv_fake_camera_get_payload` =
    // width × height × bytes per pixel (its fill checked the allocation against it); inside the
    // callback `arv_buffer_get_data` reports the received size (0), not the allocation.
    let payload = aravis_sys::arv_fake_camera_get_payload(filler.fake);
    let need = w as usize * h as usize * bpp;
    let mut size = 0usize;
    let ptr = aravis_sys::arv_buffer_get_data(buffer, &mut size) as *mut u8;
    if ptr.is_null() || need == 0 || need > payload {
        return;
    }
    // SAFETY: `ptr` points to the buffer's allocation of at least `payload >= need` bytes.
    let bytes = std::slice::from_raw_parts_mut(ptr, need);
    let frame_id = aravis_sys::arv_buffer_get_frame_id(buffer);
    let request = FillRequest {
        frame_id,
        width: w,
        height: h,
        x_offset: x0,
        y_offset: y0,
        pixel_format: known.map(|k| k.0),
        frame_period_us: reg(REG_FRAME_PERIOD_US),
        data: bytes,
    };
    let stamp =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| filler.inner.fill(request)))
            .unwrap_or(None);
    if let Some(t) = stamp {
        aravis_sys::arv_buffer_set_timestamp(buffer, t);
        aravis_sys::arv_buffer_set_system_timestamp(buffer, t);
    }
}

/// A GigE Vision device on this host; see the module doc. Dropping it stops it.
pub struct GigeDevice {
    gv: Option<GvFakeCamera>,
    fake: Option<FakeCamera>,
    filler: *mut Filler,
    id: String,
}

// SAFETY: the GObjects are thread-safe reference-counted objects (Aravis' device thread uses them
// concurrently already); the filler pointer is only dereferenced by that thread and freed in drop.
unsafe impl Send for GigeDevice {}

fn device_err(serial: &str, problem: impl Into<String>) -> DatasetsError {
    DatasetsError::Live {
        camera: format!("GigE Vision device {serial}"),
        problem: problem.into(),
    }
}

impl GigeDevice {
    /// Starts listening on `config.interface` (port 3956) and streaming what `filler` fills.
    /// Fails when the port is taken (another device on that interface), on a size of 0 or over
    /// 16384, an unknown pixel format or a frame rate outside (0, 1000] Hz.
    pub fn start(config: &GigeDeviceConfig, filler: Box<dyn FrameFiller>) -> Result<Self> {
        let serial = &config.serial;
        if serial.is_empty() || serial.len() > 15 || !serial.chars().all(|c| c.is_ascii_graphic()) {
            return Err(device_err(
                serial,
                "serial must be 1-15 printable ASCII characters",
            ));
        }
        if !(1..=16384).contains(&config.width) || !(1..=16384).contains(&config.height) {
            return Err(device_err(
                serial,
                format!(
                    "size {}x{} is not in 1..=16384",
                    config.width, config.height
                ),
            ));
        }
        let Some(code) = code_of(&config.pixel_format) else {
            return Err(device_err(
                serial,
                format!(
                    "pixel format `{}` is not offered (offered: {})",
                    config.pixel_format,
                    device_pixel_formats()
                ),
            ));
        };
        if !(config.frame_rate_hz.is_finite()
            && config.frame_rate_hz > 0.0
            && config.frame_rate_hz <= 1000.0)
        {
            return Err(device_err(
                serial,
                format!("frame rate {} Hz is not in (0, 1000]", config.frame_rate_hz),
            ));
        }
        // Aravis logs a bind failure and runs anyway: find out first whether the port is free.
        if let Ok(ip) = config.interface.parse::<std::net::Ipv4Addr>() {
            UdpSocket::bind((ip, GVCP_PORT)).map_err(|e| {
                device_err(
                    serial,
                    format!(
                        "cannot listen on {ip}:{GVCP_PORT} ({e}): another GigE Vision device or \
                         virtual cell runs on this interface"
                    ),
                )
            })?;
        }
        let gv = GvFakeCamera::new_full(Some(&config.interface), Some(serial), None);
        if !gv.is_running() {
            return Err(device_err(
                serial,
                format!("cannot start on interface {}", config.interface),
            ));
        }
        let fake = gv
            .fake_camera()
            .ok_or_else(|| device_err(serial, "no fake camera inside the device"))?;
        let period_us = (1e6 / config.frame_rate_hz).round().max(1.0) as u32;
        for (reg, v) in [
            (REG_SENSOR_WIDTH, config.width),
            (REG_SENSOR_HEIGHT, config.height),
            (REG_X_OFFSET, 0),
            (REG_Y_OFFSET, 0),
            (REG_WIDTH, config.width),
            (REG_HEIGHT, config.height),
            (REG_PIXEL_FORMAT, code),
            (REG_FRAME_PERIOD_US, period_us),
        ] {
            if !fake.write_register(reg, v) {
                return Err(device_err(
                    serial,
                    format!("cannot write register 0x{reg:x}"),
                ));
            }
        }
        let raw_fake: *mut aravis_sys::ArvFakeCamera = fake.to_glib_none().0;
        let filler = Box::into_raw(Box::new(Filler {
            inner: filler,
            fake: raw_fake,
        }));
        // SAFETY: `raw_fake` is alive (we hold `fake`), `filler` lives until drop, after the
        // device thread is joined.
        unsafe {
            aravis_sys::arv_fake_camera_set_fill_pattern(
                raw_fake,
                Some(fill_trampoline),
                filler as *mut c_void,
            );
        }
        Ok(Self {
            gv: Some(gv),
            fake: Some(fake),
            filler,
            id: format!("Aravis-Fake-{serial}"),
        })
    }

    /// The id GigE Vision clients list it under (`aravis:<id>` opens it in vservo).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// True while a client has started acquisition.
    pub fn acquiring(&self) -> bool {
        self.fake
            .as_ref()
            .and_then(|f| f.read_register(REG_ACQUISITION))
            .is_some_and(|v| v != 0)
    }

    /// The frame period the registers say (a client may have changed the frame rate), seconds.
    pub fn frame_period_s(&self) -> f64 {
        self.fake
            .as_ref()
            .and_then(|f| f.read_register(REG_FRAME_PERIOD_US))
            .map(|us| us.max(1) as f64 * 1e-6)
            .unwrap_or(1.0)
    }
}

impl Drop for GigeDevice {
    fn drop(&mut self) {
        // The last reference to the GvFakeCamera stops and joins its thread (its dispose), and
        // only then is the filler freed.
        self.gv.take();
        if let Some(fake) = self.fake.take() {
            // SAFETY: no device thread is left to call the callback; restore Aravis' pattern so
            // a stray later fill cannot reach the freed filler.
            unsafe {
                aravis_sys::arv_fake_camera_set_fill_pattern(
                    fake.to_glib_none().0,
                    None,
                    std::ptr::null_mut(),
                );
            }
        }
        if !self.filler.is_null() {
            // SAFETY: created by Box::into_raw in start, freed once.
            drop(unsafe { Box::from_raw(self.filler) });
            self.filler = std::ptr::null_mut();
        }
    }
}
