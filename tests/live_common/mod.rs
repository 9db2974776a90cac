//! Shared by the live-camera tests: Aravis's fake GigE Vision camera as a child process.
//!
//! Aravis's GigE Vision discovery broadcasts on every network interface, so each test runs in
//! its own network namespace with only loopback ([`isolated`] runs the test again under
//! `unshare --net`): no packet leaves the machine, and since every namespace has its own
//! 127.0.0.1, the tests run in parallel even though GigE Vision control always uses UDP port
//! 3956. Inside a namespace [`FakeCamera::start`] still takes a lock (a TCP listener on a fixed
//! loopback port, released when the camera is dropped) in case two cameras share one.

#![allow(dead_code)]

pub mod cell;

use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The simulator's binary (Debian `aravis-tools`).
pub const FAKE_BINARY: &str = "arv-fake-gv-camera-0.8";
const LOCK_PORT: u16 = 39_561;

/// Set in the environment of a test re-run inside its network namespace.
const NETNS_ENV: &str = "VSERVO_LIVE_NETNS";

/// Whether the calling test should go on here: `true` inside its private network namespace;
/// otherwise the test `name` (a top-level test function of the calling binary) is run again in
/// a new namespace (`unshare --net`, loopback brought up with `ip link set lo up`), its failure
/// is a panic here, and `false` is returned. Fails when the simulator is not installed or no
/// namespace can be made (not root): a test whose tool is missing fails, it does not skip.
pub fn isolated(name: &str) -> bool {
    if std::env::var_os(NETNS_ENV).is_some() {
        return true;
    }
    // DESIGN: a test whose tool is missing fails, it does not skip.
    assert!(
        installed(),
        "{FAKE_BINARY} is not installed (Debian package aravis-tools; scripts/deps.sh installs it)"
    );
    let probe = Command::new("unshare")
        .args(["--net", "--", "ip", "link", "set", "lo", "up"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    assert!(
        probe.map(|s| s.success()).unwrap_or(false),
        "cannot make a private network namespace (`unshare --net` needs root and util-linux, `ip` iproute2); Aravis discovery would broadcast on every interface"
    );
    let exe = std::env::current_exe().expect("test binary path");
    let status = Command::new("unshare")
        .args([
            "--net",
            "--",
            "sh",
            "-c",
            "ip link set lo up && exec \"$0\" \"$@\"",
        ])
        .arg(&exe)
        .args([
            "--exact",
            name,
            "--nocapture",
            "--test-threads=1",
            "--include-ignored",
        ])
        .env(NETNS_ENV, "1")
        .status()
        .expect("run the test in its network namespace");
    assert!(
        status.success(),
        "{name} failed in its network namespace ({status})"
    );
    false
}

/// A running fake camera, killed on drop.
pub struct FakeCamera {
    child: Option<Child>,
    /// Its serial number (`-s`).
    pub serial: String,
    _lock: TcpListener,
}

fn installed() -> bool {
    std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join(FAKE_BINARY).is_file()))
        .unwrap_or(false)
}

impl FakeCamera {
    /// Start a fake camera with a serial made of `tag` and the process id, and wait until
    /// discovery sees it. Panics when the simulator is not installed.
    pub fn start(tag: &str) -> Option<Self> {
        Self::start_with(tag, &[])
    }

    /// [`FakeCamera::start`] with more arguments for the simulator (`-r 1`: lose one GVSP
    /// packet in a thousand).
    pub fn start_with(tag: &str, extra: &[&str]) -> Option<Self> {
        assert!(
            installed(),
            "{FAKE_BINARY} is not installed (Debian package aravis-tools; scripts/deps.sh installs it)"
        );
        let lock_deadline = Instant::now() + Duration::from_secs(300);
        let lock = loop {
            match TcpListener::bind(("127.0.0.1", LOCK_PORT)) {
                Ok(l) => break l,
                Err(e) if Instant::now() < lock_deadline => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => panic!("fake-camera lock port {LOCK_PORT}: {e}"),
            }
        };
        // Holding the lock, any device already answering on 127.0.0.1 is not ours (it would
        // take the control port and serve in our camera's place).
        if let Some(d) = vservo_datasets::live::aravis::list_aravis()
            .iter()
            .find(|d| d.address == "127.0.0.1")
        {
            panic!(
                "a GigE Vision device already serves 127.0.0.1 ({}): stop it before these tests",
                d.id
            );
        }
        let serial = format!("{tag}{}", std::process::id());
        let child = Command::new(FAKE_BINARY)
            .args(["-i", "127.0.0.1", "-s", &serial])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start the fake camera");
        let cam = Self {
            child: Some(child),
            serial,
            _lock: lock,
        };
        // Ready when discovery lists it (the process needs a few ms to bind its sockets).
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if vservo_datasets::live::aravis::list_aravis()
                .iter()
                .any(|d| d.id == cam.id())
            {
                return Some(cam);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!(
            "the fake camera {} did not show up in discovery within 10 s",
            cam.id()
        );
    }

    /// Its device id.
    pub fn id(&self) -> String {
        format!("Aravis-Fake-{}", self.serial)
    }

    /// Kill it now (mid-stream faults).
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for FakeCamera {
    fn drop(&mut self) {
        self.kill();
    }
}
