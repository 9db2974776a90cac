//! The virtual cell (`vservo virtual-cell`) as a child process, for the tests that servo or
//! stream against it (tests/virtual_cell.rs, tests/live.rs).

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One cell at a time on this machine: each test runs in its own network namespace, but two
/// cells rendering beside two clients overload two cores, and the fake camera does not resend
/// lost GVSP packets.
pub fn one_cell_at_a_time() -> std::fs::File {
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(std::env::temp_dir().join("vservo-virtual-cell-tests.lock"))
        .unwrap();
    f.lock().unwrap();
    f
}

/// The cell as a child process; SIGINT (the Ctrl-C path) on `stop`, killed on drop.
pub struct CellProcess {
    child: Option<Child>,
}

impl CellProcess {
    pub fn start(args: &[&str]) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_vservo"))
            .arg("virtual-cell")
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start vservo virtual-cell");
        Self { child: Some(child) }
    }

    /// Waits until discovery lists `id`.
    pub fn wait_camera(&mut self, id: &str) {
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if vservo_datasets::live::aravis::list_aravis()
                .iter()
                .any(|d| d.id == id)
            {
                return;
            }
            if let Some(st) = self.child.as_mut().unwrap().try_wait().unwrap() {
                let out = self.child.take().unwrap().wait_with_output().unwrap();
                panic!(
                    "virtual-cell exited ({st}) before its camera showed up: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
            }
        }
        panic!("the cell's camera {id} did not show up in discovery within 20 s");
    }

    /// Ctrl-C; returns (exit ok, stdout, stderr).
    pub fn stop(mut self) -> (bool, String, String) {
        let child = self.child.take().unwrap();
        let pid = child.id().to_string();
        let _ = Command::new("kill").args(["-INT", &pid]).status();
        let out = child.wait_with_output().unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    }
}

impl Drop for CellProcess {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
