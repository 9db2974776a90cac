//! The live view (`--live [ADDR]`): a Foxglove WebSocket server (the `foxglove` crate,
//! subprotocol `foxglove.sdk.v1`) that streams every step the MCAP recorder writes, as it
//! happens, on the same topics.
//!
//! | topic | live schema (encoding) | `run.mcap` |
//! |---|---|---|
//! | `/<cam>/image_raw` (raw) or `/<cam>/image/compressed` (`--live-jpeg Q`) | `foxglove.RawImage` / `foxglove.CompressedImage` (protobuf) | `sensor_msgs/msg/Image` / `CompressedImage` (cdr), same pixels |
//! | `/<cam>/camera_info` | `foxglove.CameraCalibration` (protobuf) | `sensor_msgs/msg/CameraInfo`, same numbers |
//! | `/<cam>/annotations` | `foxglove.ImageAnnotations` (protobuf) | the same bytes |
//! | `/vservo/features`, `/vservo/task_error`, ... | JSON with its JSON schema | the same bytes |
//! | `/vservo/<side>/joint_states`, `.../joint_commands` | `sensor_msgs/msg/JointState` (cdr, ros2msg schema) | the same bytes |
//! | `/vservo/live/status` | JSON `vservo.LiveStatus`, once at the end | (live only) |
//!
//! Frames and calibrations go out in Foxglove's own schemas (what every Foxglove panel reads
//! without a ROS 2 decoder); everything else is byte for byte what the recorder writes. Log
//! times are the recording's (simulation or capture time). Messages written outside the
//! steps (calibrations, the taught frame) are latched: a client that subscribes later gets the
//! last one at once.
//!
//! Back-pressure, in two stages, neither of which ever waits:
//! - The loop hands each step (its messages, frames copied only while a client is subscribed)
//!   to the live thread through a queue of `queue_steps` steps; when the queue is full the step
//!   is dropped for every client and counted (`steps_dropped_busy`: the live thread, which
//!   encodes and copies, is behind).
//! - The live thread logs to the server, which copies each message into every subscribed
//!   client's outbox (`12 * queue_steps` messages, at least 32) and never blocks: a client that
//!   does not read fills its outbox and the server drops its oldest messages. The `foxglove`
//!   crate does not count those drops, so the live thread counts them itself from the kernel's
//!   view of each connection (Linux `/proc/net/tcp`, `/proc/net/tcp6`): a step published while
//!   a client's TCP send queue is non-empty and has not moved over the last two steps is a step
//!   that client is taken not to get (`steps_dropped` per client address). An estimate: it
//!   includes steps that still fitted into the outbox (at most `12 * queue_steps` messages) and
//!   misses the drops of a client that reads, but slower than the loop.
//!
//! [`LiveLink::finish`] publishes the status message, stops the server and reports both counts
//! (the commands print the report as one `live:` line on stderr; never in `summary.json`, which
//! a live view must not change).

use anyhow::{Context, Result};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{
    ChannelBuilder, PartialMetadata, RawChannel, Schema, SinkId, WebSocketServerHandle,
};
use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Sender};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;
use vservo_datasets::mcap::foxglove::{self as fg, CameraCalibration, CompressedImage, RawImage};
use vservo_datasets::mcap::pixels::encode_raw;
use vservo_datasets::mcap::ros2::CameraInfo;
use vservo_datasets::mcap::SchemaSpec;
use vservo_vision::{Frame, FrameImage};

/// `--live` without an address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// The live link's own topic: one `vservo.LiveStatus` message when the run has ended.
pub const STATUS_TOPIC: &str = "/vservo/live/status";
/// Longest wait at the end for the clients of `--live-wait` to disconnect.
const FINISH_WAIT: Duration = Duration::from_secs(10);

/// How the live view serves.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveOptions {
    /// `HOST:PORT` to listen on (port 0: any free port; [`LiveLink::addr`] says which).
    pub addr: String,
    /// Frames as JPEG of this quality (1..=100); raw when `None`.
    pub jpeg_quality: Option<u8>,
    /// Before the first step, wait until this many clients have subscribed to every channel
    /// (and at the end, up to 10 s, until they have disconnected): for tests and for watching
    /// a short run from its first frame.
    pub wait_clients: usize,
    /// Steps the loop may hand to the live thread before it drops them.
    pub queue_steps: usize,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            addr: DEFAULT_ADDR.into(),
            jpeg_quality: None,
            wait_clients: 0,
            queue_steps: 4,
        }
    }
}

/// What a live view did, for the `live:` line.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LiveReport {
    /// The address served.
    pub addr: String,
    /// Steps handed to the live thread and published.
    pub steps_published: u64,
    /// Steps dropped because the live thread was behind (for every client).
    pub steps_dropped_busy: u64,
    /// Steps published while a client read nothing, by client address.
    pub steps_dropped: BTreeMap<String, u64>,
    /// Clients that subscribed to something.
    pub clients: u64,
}

impl std::fmt::Display for LiveReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "live: ws://{} served {} clients: {} steps published, {} dropped (live thread busy)",
            self.addr, self.clients, self.steps_published, self.steps_dropped_busy
        )?;
        let stalled: Vec<String> = self
            .steps_dropped
            .iter()
            .filter(|(_, n)| **n > 0)
            .map(|(a, n)| format!("{n} for {a}"))
            .collect();
        if stalled.is_empty() {
            write!(f, ", none dropped for a client")
        } else {
            write!(
                f,
                ", dropped for clients not reading: {}",
                stalled.join(", ")
            )
        }
    }
}

/// Parse `HOST:PORT` (an IP address or a host name that resolves, e.g. `localhost`).
pub fn parse_addr(addr: &str) -> Result<SocketAddr> {
    let bad = |why: &str| {
        anyhow::anyhow!("--live {addr}: {why} (expected HOST:PORT, e.g. {DEFAULT_ADDR})")
    };
    if let Ok(a) = addr.parse::<SocketAddr>() {
        return Ok(a);
    }
    let (host, port) = addr.rsplit_once(':').ok_or_else(|| bad("no port"))?;
    let port: u16 = port
        .parse()
        .map_err(|_| bad("the port is not a number 0..65535"))?;
    if host.is_empty() {
        return Err(bad("no host"));
    }
    (host, port)
        .to_socket_addrs()
        .map_err(|e| bad(&format!("unknown host: {e}")))?
        .next()
        .ok_or_else(|| bad("the host has no address"))
}

/// What a message is, which fixes its live schema.
#[derive(Debug, Clone, Copy)]
enum Kind<'a> {
    /// A frame: `foxglove.RawImage` or `foxglove.CompressedImage`.
    Frame,
    /// `foxglove.CameraCalibration`.
    Calibration,
    /// Bytes in a schema the recorder uses too (annotations, JSON, joint states).
    Same(&'a SchemaSpec),
    /// The status message.
    Status,
}

#[derive(Debug, Clone)]
enum Payload {
    Frame(Frame),
    Calibration(Box<CameraInfo>),
    Bytes(Vec<u8>),
}

#[derive(Debug, Clone)]
struct Message {
    channel: Arc<RawChannel>,
    t_ns: u64,
    payload: Payload,
}

enum Job {
    /// One step's messages (counted as a published step).
    Step(Vec<Message>),
    /// The latched message of a channel changed: deliver it to its subscribers.
    Latched(u64),
    /// A client subscribed to a channel: deliver its latched message, if any.
    Subscribed(SinkId, u64),
    /// The end-of-run status, to every subscriber.
    Status(Box<Message>),
    Stop,
}

/// Who is subscribed to what (kept by the server listener).
#[derive(Default)]
struct Subscriptions {
    /// Channel ids by client sink.
    by_sink: HashMap<SinkId, BTreeSet<u64>>,
    /// Clients that ever subscribed.
    clients: u64,
}

struct Shared {
    subs: Mutex<Subscriptions>,
    changed: Condvar,
    /// Last message of each latched channel and its version, by channel id.
    latched: Mutex<HashMap<u64, (u64, Message)>>,
    jobs: Mutex<Sender<Job>>,
    /// True while some client is subscribed to something (frames are copied only then).
    watched: AtomicBool,
}

struct Listener(Arc<Shared>);

impl ServerListener for Listener {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let Some(sink) = client.sink_id() else {
            return;
        };
        let id = u64::from(channel.id());
        if let Ok(mut s) = self.0.subs.lock() {
            let fresh = !s.by_sink.contains_key(&sink);
            s.by_sink.entry(sink).or_default().insert(id);
            if fresh {
                s.clients += 1;
            }
            self.0.watched.store(true, Ordering::SeqCst);
        }
        self.0.changed.notify_all();
        if let Ok(jobs) = self.0.jobs.lock() {
            let _ = jobs.send(Job::Subscribed(sink, id));
        }
    }

    fn on_unsubscribe(&self, client: Client, channel: ChannelView) {
        let Some(sink) = client.sink_id() else {
            return;
        };
        if let Ok(mut s) = self.0.subs.lock() {
            if let Some(set) = s.by_sink.get_mut(&sink) {
                set.remove(&u64::from(channel.id()));
                if set.is_empty() {
                    s.by_sink.remove(&sink);
                }
            }
            self.0
                .watched
                .store(!s.by_sink.is_empty(), Ordering::SeqCst);
        }
        self.0.changed.notify_all();
    }
}

/// The loop's side of the live view: cheap to clone (the recorder keeps one); see the module
/// doc.
#[derive(Clone)]
pub struct LiveLink(Arc<Inner>);

struct Inner {
    opts: LiveOptions,
    addr: SocketAddr,
    ctx: Arc<foxglove::Context>,
    shared: Arc<Shared>,
    channels: Mutex<HashMap<String, Arc<RawChannel>>>,
    pending: Mutex<Vec<Message>>,
    /// The first step still waits for `wait_clients`.
    waiting: AtomicBool,
    in_flight: Arc<AtomicUsize>,
    published: Arc<AtomicU64>,
    dropped_busy: AtomicU64,
    /// Log time of the last message, ns (the status message's).
    last_t_ns: AtomicU64,
    server: Mutex<Option<WebSocketServerHandle>>,
    thread: Mutex<Option<JoinHandle<BTreeMap<String, u64>>>>,
}

impl std::fmt::Debug for LiveLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LiveLink(ws://{})", self.0.addr)
    }
}

impl PartialEq for LiveLink {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl LiveLink {
    /// Start serving at `opts.addr`. A bad address or a port in use is a one-line error naming
    /// the address.
    pub fn start(opts: &LiveOptions) -> Result<Self> {
        if let Some(q) = opts.jpeg_quality {
            anyhow::ensure!(
                (1..=100).contains(&q),
                "--live-jpeg {q}: the quality must be 1..=100"
            );
        }
        anyhow::ensure!(
            opts.queue_steps >= 1,
            "--live-queue 0: must be at least 1 step"
        );
        let want = parse_addr(&opts.addr)?;
        let (tx, rx) = channel::<Job>();
        let shared = Arc::new(Shared {
            subs: Mutex::new(Subscriptions::default()),
            changed: Condvar::new(),
            latched: Mutex::new(HashMap::new()),
            jobs: Mutex::new(tx),
            watched: AtomicBool::new(false),
        });
        let ctx = foxglove::Context::new();
        let server = ctx
            .websocket_server()
            .name(format!("vservo {}", env!("CARGO_PKG_VERSION")))
            .bind(want.ip().to_string(), want.port())
            .message_backlog_size((12 * opts.queue_steps).max(32))
            .listener(Arc::new(Listener(Arc::clone(&shared))))
            .start_blocking()
            .map_err(|e| {
                let why = match &e {
                    foxglove::FoxgloveError::Bind(io) => format!("cannot listen: {io}"),
                    other => other.to_string(),
                };
                anyhow::anyhow!("--live {}: {}", opts.addr, why.replace('\n', " "))
            })?;
        let addr = SocketAddr::new(want.ip(), server.port());
        let in_flight = Arc::new(AtomicUsize::new(0));
        let published = Arc::new(AtomicU64::new(0));
        let thread = {
            let in_flight = Arc::clone(&in_flight);
            let published = Arc::clone(&published);
            let shared = Arc::clone(&shared);
            let jpeg = opts.jpeg_quality;
            let port = addr.port();
            std::thread::Builder::new()
                .name("live-view".into())
                .spawn(move || {
                    let mut stalls = StallCounter::new(port);
                    // (client, channel, version) of the latched messages delivered: each
                    // client gets each version once, whether it subscribed before or after.
                    let mut delivered = BTreeSet::new();
                    let latched =
                        |ch: u64| shared.latched.lock().ok().and_then(|l| l.get(&ch).cloned());
                    while let Ok(job) = rx.recv() {
                        match job {
                            Job::Step(batch) => {
                                for m in &batch {
                                    publish(m, jpeg, None);
                                }
                                in_flight.fetch_sub(1, Ordering::SeqCst);
                                published.fetch_add(1, Ordering::SeqCst);
                                stalls.observe();
                            }
                            Job::Latched(ch) => {
                                let Some((version, m)) = latched(ch) else {
                                    continue;
                                };
                                let sinks: Vec<SinkId> = match shared.subs.lock() {
                                    Ok(s) => s
                                        .by_sink
                                        .iter()
                                        .filter(|(_, chans)| chans.contains(&ch))
                                        .map(|(sink, _)| *sink)
                                        .collect(),
                                    Err(_) => Vec::new(),
                                };
                                for sink in sinks {
                                    if delivered.insert((sink, ch, version)) {
                                        publish(&m, jpeg, Some(sink));
                                    }
                                }
                            }
                            Job::Subscribed(sink, ch) => {
                                if let Some((version, m)) = latched(ch) {
                                    if delivered.insert((sink, ch, version)) {
                                        publish(&m, jpeg, Some(sink));
                                    }
                                }
                            }
                            Job::Status(m) => publish(&m, jpeg, None),
                            Job::Stop => break,
                        }
                    }
                    stalls.counts
                })
                .context("start the live-view thread")?
        };
        let link = Self(Arc::new(Inner {
            opts: opts.clone(),
            addr,
            ctx,
            shared,
            channels: Mutex::new(HashMap::new()),
            pending: Mutex::new(Vec::new()),
            waiting: AtomicBool::new(opts.wait_clients > 0),
            in_flight,
            published,
            dropped_busy: AtomicU64::new(0),
            last_t_ns: AtomicU64::new(0),
            server: Mutex::new(Some(server)),
            thread: Mutex::new(Some(thread)),
        }));
        link.channel(STATUS_TOPIC, Kind::Status)?;
        Ok(link)
    }

    /// The address served (with the port chosen for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.0.addr
    }

    /// The one line a client (or a test) reads to find the server.
    pub fn banner(&self) -> String {
        let wait = match self.0.opts.wait_clients {
            0 => String::new(),
            n => format!("; the loop waits for {n} client(s)"),
        };
        let frames = match self.0.opts.jpeg_quality {
            Some(q) => format!("JPEG frames, quality {q}"),
            None => "raw frames".to_string(),
        };
        format!(
            "live: ws://{} (foxglove.sdk.v1, {frames}{wait})",
            self.0.addr
        )
    }

    /// The live topic of a recorded frame topic: `/<cam>/image_raw` raw, `/<cam>/image/compressed`
    /// with `--live-jpeg`, whatever the recording holds.
    pub fn frame_topic(&self, recorded: &str) -> String {
        let base = recorded
            .strip_suffix("/image_raw")
            .or_else(|| recorded.strip_suffix("/image/compressed"))
            .unwrap_or(recorded);
        match self.0.opts.jpeg_quality {
            Some(_) => format!("{base}/image/compressed"),
            None => format!("{base}/image_raw"),
        }
    }

    fn channel(&self, topic: &str, kind: Kind<'_>) -> Result<Arc<RawChannel>> {
        let mut channels = self
            .0
            .channels
            .lock()
            .map_err(|_| anyhow::anyhow!("live view: channel table poisoned"))?;
        if let Some(c) = channels.get(topic) {
            return Ok(Arc::clone(c));
        }
        let (schema, encoding) = match kind {
            Kind::Frame => {
                let name = match self.0.opts.jpeg_quality {
                    Some(_) => fg::COMPRESSED_IMAGE,
                    None => fg::RAW_IMAGE,
                };
                (protobuf_schema(name)?, "protobuf".to_string())
            }
            Kind::Calibration => (protobuf_schema(fg::CAMERA_CALIBRATION)?, "protobuf".into()),
            Kind::Same(s) => (
                Schema::new(
                    s.name.clone(),
                    s.encoding.clone(),
                    Cow::Owned(s.data.clone()),
                ),
                s.message_encoding.clone(),
            ),
            Kind::Status => (
                Schema::new(
                    "vservo.LiveStatus",
                    "jsonschema",
                    Cow::Owned(status_schema().to_string().into_bytes()),
                ),
                "json".into(),
            ),
        };
        let c = ChannelBuilder::new(topic)
            .context(&self.0.ctx)
            .schema(schema)
            .message_encoding(encoding)
            .build_raw()
            .map_err(|e| anyhow::anyhow!("live view: channel {topic}: {e}"))?;
        channels.insert(topic.to_string(), Arc::clone(&c));
        Ok(c)
    }

    /// True when the message should be kept: a client is subscribed, or the first step still
    /// waits for one.
    fn wanted(&self) -> bool {
        self.0.shared.watched.load(Ordering::SeqCst) || self.0.waiting.load(Ordering::SeqCst)
    }

    /// Queue a message of the current step; a latched one goes out at once (to whoever is
    /// subscribed) and is kept for later subscribers.
    fn push(
        &self,
        topic: &str,
        kind: Kind<'_>,
        t_ns: u64,
        latched: bool,
        payload: impl FnOnce() -> Payload,
    ) -> Result<()> {
        let channel = self.channel(topic, kind)?;
        self.0.last_t_ns.fetch_max(t_ns, Ordering::SeqCst);
        if !(latched || self.wanted()) {
            return Ok(());
        }
        let m = Message {
            channel,
            t_ns,
            payload: payload(),
        };
        if latched {
            let mut l = self
                .0
                .shared
                .latched
                .lock()
                .map_err(|_| anyhow::anyhow!("live view: latched messages poisoned"))?;
            let ch = u64::from(m.channel.id());
            let version = l.get(&ch).map_or(0, |(v, _)| v + 1);
            l.insert(ch, (version, m));
            drop(l);
            return self.send(Job::Latched(ch));
        }
        if let Ok(mut p) = self.0.pending.lock() {
            p.push(m);
        }
        Ok(())
    }

    /// A frame on the live topic of `recorded_topic` ([`LiveLink::frame_topic`]), stamped `t_ns`;
    /// `latched`: written outside the steps (the taught frame).
    pub fn frame(
        &self,
        recorded_topic: &str,
        frame: &Frame,
        t_ns: u64,
        latched: bool,
    ) -> Result<()> {
        let topic = self.frame_topic(recorded_topic);
        self.push(&topic, Kind::Frame, t_ns, latched, || {
            let mut f = frame.clone();
            f.stamp_ns = t_ns;
            Payload::Frame(f)
        })
    }

    /// A camera calibration as `foxglove.CameraCalibration` (latched).
    pub fn camera_info(&self, topic: &str, info: &CameraInfo, t_ns: u64) -> Result<()> {
        self.push(topic, Kind::Calibration, t_ns, true, || {
            Payload::Calibration(Box::new(info.clone()))
        })
    }

    /// A message already serialised in `schema` (annotations, JSON, joint states): the bytes the
    /// recorder writes. `encode` runs only when the message goes out.
    pub fn message(
        &self,
        topic: &str,
        schema: &SchemaSpec,
        t_ns: u64,
        encode: impl FnOnce() -> Vec<u8>,
    ) -> Result<()> {
        self.push(topic, Kind::Same(schema), t_ns, false, || {
            Payload::Bytes(encode())
        })
    }

    /// The messages since the last call form one step: hand them to the live thread, or drop
    /// them (counted) when it is `queue_steps` behind. The first step waits for `wait_clients`.
    pub fn end_step(&self) -> Result<()> {
        if self.0.waiting.load(Ordering::SeqCst) {
            self.wait_for_clients()?;
            self.0.waiting.store(false, Ordering::SeqCst);
        }
        let batch = match self.0.pending.lock() {
            Ok(mut p) => std::mem::take(&mut *p),
            Err(_) => anyhow::bail!("live view: pending messages poisoned"),
        };
        if batch.is_empty() {
            return Ok(());
        }
        if !self.0.shared.watched.load(Ordering::SeqCst) {
            return Ok(());
        }
        if self.0.in_flight.load(Ordering::SeqCst) >= self.0.opts.queue_steps {
            self.0.dropped_busy.fetch_add(1, Ordering::SeqCst);
            return Ok(());
        }
        self.0.in_flight.fetch_add(1, Ordering::SeqCst);
        self.send(Job::Step(batch))
    }

    fn send(&self, job: Job) -> Result<()> {
        let jobs = self
            .0
            .shared
            .jobs
            .lock()
            .map_err(|_| anyhow::anyhow!("live view: job queue poisoned"))?;
        jobs.send(job)
            .map_err(|_| anyhow::anyhow!("live view: the live thread has stopped"))
    }

    /// Wait until `wait_clients` clients have subscribed to every channel made so far.
    fn wait_for_clients(&self) -> Result<()> {
        let ids: BTreeSet<u64> = match self.0.channels.lock() {
            Ok(c) => c.values().map(|c| u64::from(c.id())).collect(),
            Err(_) => anyhow::bail!("live view: channel table poisoned"),
        };
        let n = self.0.opts.wait_clients;
        eprintln!(
            "live: waiting for {n} client(s) to subscribe to all {} channels",
            ids.len()
        );
        let mut subs = self
            .0
            .shared
            .subs
            .lock()
            .map_err(|_| anyhow::anyhow!("live view: subscriptions poisoned"))?;
        while subs.by_sink.values().filter(|s| ids.is_subset(s)).count() < n {
            subs = self
                .0
                .shared
                .changed
                .wait(subs)
                .map_err(|_| anyhow::anyhow!("live view: subscriptions poisoned"))?;
        }
        Ok(())
    }

    /// End the live view: publish what is pending and the status message, wait (with
    /// `wait_clients`, up to 10 s) for the clients to disconnect, stop the server, report.
    pub fn finish(&self) -> Result<LiveReport> {
        self.end_step()?;
        let thread = self.0.thread.lock().ok().and_then(|mut t| t.take());
        let Some(thread) = thread else {
            anyhow::bail!("live view: already finished");
        };
        let status = self.channel(STATUS_TOPIC, Kind::Status)?;
        let published = self.0.published.load(Ordering::SeqCst)
            + self.0.in_flight.load(Ordering::SeqCst) as u64;
        let dropped_busy = self.0.dropped_busy.load(Ordering::SeqCst);
        let body = serde_json::json!({
            "state": "finished",
            "steps_published": published,
            "steps_dropped_busy": dropped_busy,
        });
        self.send(Job::Status(Box::new(Message {
            channel: status,
            t_ns: self.0.last_t_ns.load(Ordering::SeqCst),
            payload: Payload::Bytes(body.to_string().into_bytes()),
        })))?;
        self.send(Job::Stop)?;
        let stalled = thread
            .join()
            .map_err(|_| anyhow::anyhow!("live view: the live thread panicked"))?;
        if self.0.opts.wait_clients > 0 {
            if let Ok(subs) = self.0.shared.subs.lock() {
                let _ = self
                    .0
                    .shared
                    .changed
                    .wait_timeout_while(subs, FINISH_WAIT, |s| !s.by_sink.is_empty());
            }
        }
        if let Some(server) = self.0.server.lock().ok().and_then(|mut s| s.take()) {
            server.stop().wait_blocking();
        }
        let clients = self.0.shared.subs.lock().map(|s| s.clients).unwrap_or(0);
        Ok(LiveReport {
            addr: self.0.addr.to_string(),
            steps_published: self.0.published.load(Ordering::SeqCst),
            steps_dropped_busy: dropped_busy,
            steps_dropped: stalled,
            clients,
        })
    }
}

fn protobuf_schema(name: &str) -> Result<Schema> {
    let data = fg::schema_data(name).with_context(|| format!("live view: no schema {name}"))?;
    Ok(Schema::new(name, "protobuf", Cow::Owned(data)))
}

fn status_schema() -> serde_json::Value {
    serde_json::json!({
        "title": "vservo.LiveStatus",
        "type": "object",
        "properties": {
            "state": {"type": "string"},
            "steps_published": {"type": "integer"},
            "steps_dropped_busy": {"type": "integer"}
        }
    })
}

/// Encode one message in its live schema and log it (to one client, or to every subscriber).
fn publish(m: &Message, jpeg: Option<u8>, sink: Option<SinkId>) {
    if !m.channel.has_sinks() {
        return;
    }
    let bytes = match &m.payload {
        Payload::Bytes(b) => Cow::Borrowed(b.as_slice()),
        Payload::Calibration(c) => Cow::Owned(calibration(c, m.t_ns).encode()),
        Payload::Frame(f) => match encode_frame(f, jpeg) {
            Some(b) => Cow::Owned(b),
            None => return,
        },
    };
    m.channel.log_with_meta_to_sink(
        &bytes,
        PartialMetadata {
            log_time: Some(m.t_ns),
        },
        sink,
    );
}

fn calibration(c: &CameraInfo, t_ns: u64) -> CameraCalibration {
    CameraCalibration {
        stamp_ns: t_ns,
        frame_id: c.header.frame_id.clone(),
        width: c.width,
        height: c.height,
        distortion_model: c.distortion_model.clone(),
        d: c.d.clone(),
        k: c.k.to_vec(),
        r: c.r.to_vec(),
        p: c.p.to_vec(),
    }
}

/// A frame as `foxglove.RawImage` (mono8 / rgb8, the recorder's encodings) or as a JPEG
/// `foxglove.CompressedImage`; `None` when JPEG encoding fails (the frame is skipped).
pub fn encode_frame(f: &Frame, jpeg: Option<u8>) -> Option<Vec<u8>> {
    match jpeg {
        None => {
            let (encoding, step, data) = encode_raw(&f.image);
            let (width, height) = f.image.dimensions();
            Some(
                RawImage {
                    stamp_ns: f.stamp_ns,
                    frame_id: f.camera_id.clone(),
                    width,
                    height,
                    encoding: encoding.into(),
                    step,
                    data,
                }
                .encode(),
            )
        }
        Some(q) => {
            let mut out = Vec::new();
            let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, q);
            let r = match &f.image {
                FrameImage::Gray(g) => enc.encode_image(g),
                FrameImage::Rgb(c) => enc.encode_image(c),
            };
            r.ok()?;
            Some(
                CompressedImage {
                    stamp_ns: f.stamp_ns,
                    frame_id: f.camera_id.clone(),
                    data: &out,
                    format: "jpeg".into(),
                }
                .encode(),
            )
        }
    }
}

/// Counts, per client connection of the server's port, the steps published while that
/// connection's TCP send queue was non-empty and had not moved over the last two steps (the
/// client read nothing): see the module doc.
struct StallCounter {
    port: u16,
    /// Last send queue of each connection and for how many observations it has not moved.
    last_tx: HashMap<String, (u64, u32)>,
    counts: BTreeMap<String, u64>,
}

impl StallCounter {
    fn new(port: u16) -> Self {
        Self {
            port,
            last_tx: HashMap::new(),
            counts: BTreeMap::new(),
        }
    }

    fn observe(&mut self) {
        let now = server_send_queues(self.port);
        self.observe_queues(now);
    }

    /// A step counts for a connection whose non-empty send queue has not moved over the last
    /// two steps: one still step is common for a reading client that is short of CPU (or busy
    /// with a large frame), two in a row mean it is not reading.
    fn observe_queues(&mut self, now: HashMap<String, u64>) {
        let mut next = HashMap::new();
        for (peer, tx) in now {
            let still = match self.last_tx.get(&peer) {
                Some((last, n)) if tx > 0 && *last == tx => n + 1,
                _ => 0,
            };
            let count = self.counts.entry(peer.clone()).or_insert(0);
            if still >= 2 {
                *count += 1;
            }
            next.insert(peer, (tx, still));
        }
        self.last_tx = next;
    }
}

/// The send queue (bytes) of each established TCP connection whose local port is `port`, by
/// peer address, from `/proc/net/tcp` and `/proc/net/tcp6` (empty where they do not exist).
fn server_send_queues(port: u16) -> HashMap<String, u64> {
    let mut out = HashMap::new();
    for file in ["/proc/net/tcp", "/proc/net/tcp6"] {
        if let Ok(text) = std::fs::read_to_string(file) {
            out.extend(parse_proc_net_tcp(&text, port));
        }
    }
    out
}

/// Parse the table of `/proc/net/tcp(6)`: established (`st` 01) rows with local port `port`,
/// peer `ip:port` -> `tx_queue`. Rows that do not parse are skipped.
fn parse_proc_net_tcp(text: &str, port: u16) -> Vec<(String, u64)> {
    text.lines()
        .skip(1)
        .filter_map(|line| {
            let cols: Vec<&str> = line.split_whitespace().collect();
            let (local, remote, state, queues) =
                (cols.get(1)?, cols.get(2)?, cols.get(3)?, cols.get(4)?);
            let (_, lport) = local.rsplit_once(':')?;
            if u16::from_str_radix(lport, 16).ok()? != port || *state != "01" {
                return None;
            }
            let (rip, rport) = remote.rsplit_once(':')?;
            let rport = u16::from_str_radix(rport, 16).ok()?;
            let tx = u64::from_str_radix(queues.split(':').next()?, 16).ok()?;
            Some((format!("{}:{rport}", proc_ip(rip)?), tx))
        })
        .collect()
}

/// An address of `/proc/net/tcp(6)`: 32-bit words in host (little-endian) order.
fn proc_ip(hex: &str) -> Option<String> {
    let words: Vec<u32> = (0..hex.len() / 8)
        .map(|k| u32::from_str_radix(hex.get(8 * k..8 * k + 8)?, 16).ok())
        .collect::<Option<_>>()?;
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    match bytes.len() {
        4 => Some(std::net::Ipv4Addr::new(bytes[0], bytes[1], bytes[2], bytes[3]).to_string()),
        16 => {
            let a: [u8; 16] = bytes.try_into().ok()?;
            let v6 = std::net::Ipv6Addr::from(a);
            Some(match v6.to_ipv4_mapped() {
                Some(v4) => v4.to_string(),
                None => format!("[{v6}]"),
            })
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_or_name_the_input() {
        assert_eq!(parse_addr("127.0.0.1:0").unwrap().port(), 0);
        assert_eq!(parse_addr("localhost:8765").unwrap().port(), 8765);
        for bad in [
            "127.0.0.1",
            "127.0.0.1:99999",
            ":80",
            "no.such.host.invalid:80",
        ] {
            let e = parse_addr(bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("--live {bad}: ")), "{e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn proc_net_tcp_rows_give_peers_and_send_queues() {
        let text = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode\n   \
             0: 0100007F:223D 0100007F:D431 01 0003A000:00000000 01:00000014 00000000  1000        0 123 1\n   \
             1: 0100007F:223D 00000000:0000 0A 00000000:00000000 00:00000000 00000000  1000        0 124 1\n   \
             2: 0100007F:1F90 0100007F:D432 01 00000010:00000000 00:00000000 00000000  1000        0 125 1\n   \
             3: garbage\n";
        let rows = parse_proc_net_tcp(text, 0x223D);
        assert_eq!(rows, vec![("127.0.0.1:54321".to_string(), 0x3A000)]);
        let v6 = "h\n 0: 00000000000000000000000001000000:223D 0000000000000000FFFF00000100007F:D431 01 00000005:00000000 00:0 0 0 0 1\n";
        assert_eq!(
            parse_proc_net_tcp(v6, 0x223D),
            vec![("127.0.0.1:54321".to_string(), 5)]
        );
    }

    #[test]
    fn a_stuck_send_queue_counts_steps() {
        let mut s = StallCounter::new(1);
        // a: reading (moving or empty), one still step; b: stuck from the second step on.
        for tx in [
            [0u64, 100],
            [7, 200],
            [7, 200],
            [0, 200],
            [50, 200],
            [0, 200],
        ] {
            s.observe_queues([("a".to_string(), tx[0]), ("b".to_string(), tx[1])].into());
        }
        assert_eq!(s.counts["a"], 0);
        assert_eq!(s.counts["b"], 3);
    }
}
