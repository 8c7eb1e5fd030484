//! The emulated USB bus: virtual NXTs that an unmodified libusb (nxt-learn's own `rusb`,
//! nxt-python's pyusb) finds on `/dev/bus/usb`, through umockdev's `LD_PRELOAD` testbed.
//!
//! Owns the device description of each brick (written here, after the LEGO firmware's
//! descriptors), the serving loop (every bulk OUT packet goes to that brick's firmware
//! emulation on [`Interface::Usb`], every reply goes back as one bulk IN packet after the USB
//! link model's delay), the bus faults (unplug and re-plug at given times, a busy interface, a
//! permission error on open, a stalled endpoint) and the child command that runs on the bus.
//!
//! The usbdevfs ioctls themselves are answered by `scripts/usb-bus-handler`, a small Python
//! program (UMockdev.IoctlBase is only reachable through GObject introspection), embedded here
//! and run with the system python3. It is transport only: it never interprets a telegram. The
//! pipe between us carries frames `kind u8, brick u8, len u16 LE, payload` (see the script).
//!
//! Key types: [`UsbBusOptions`], [`UsbFault`], [`UsbBusReport`]; [`run`] serves until the child
//! command exits and returns its exit status.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::fmt::Display;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::sim::firmware::{Interface, VirtualBrick};
use crate::sim::link_model::{LinkModel, LinkModelKind};

/// The ioctl handler, embedded so an installed binary needs no source tree.
const HANDLER: &str = include_str!("../../scripts/usb-bus-handler");
/// The handler's exit status when `gi` or the UMockdev typelib is missing.
const HANDLER_NO_GI: i32 = 3;
/// The firmware's USB buffer and the endpoints' wMaxPacketSize (FW d_usb.c:24-27).
const PACKET: usize = 64;

/// Why the bus could not run.
#[derive(Debug, thiserror::Error)]
pub enum UsbBusError {
    /// umockdev, its typelib or python3-gi is not installed.
    #[error("{0}")]
    Unavailable(String),
    /// A bad option.
    #[error("{0}")]
    BadOption(String),
    /// The handler or the child misbehaved, or the OS refused something.
    #[error("{0}")]
    Failed(String),
}

/// A fault on the emulated bus, for one brick (`bN:` prefix, 1-based; default the first).
///
/// Spelled `unplug@MS[:BACK_MS]` (the device leaves the bus MS after the command starts and,
/// with BACK_MS, returns then), `unplug-after@N[:BACK_MS]` (it leaves when bulk OUT packet N+1
/// arrives, that packet lost with it, and with BACK_MS returns BACK_MS after it left: tied to
/// the traffic, not the clock, so a late or loaded command meets it at the same point), `busy` (CLAIMINTERFACE answers EBUSY, as when another program
/// holds it), `eacces` (the device node cannot be opened: mode 000, and the command runs
/// without CAP_DAC_OVERRIDE when started as root) or `stall@N` (bulk OUT packet N halts the
/// endpoint until the host clears it).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case", tag = "fault")]
pub enum UsbFault {
    /// Remove the device at `at_ms`, add it back at `back_ms`.
    Unplug {
        /// Which brick (0-based).
        brick: usize,
        /// When it leaves, ms after the command starts.
        at_ms: u64,
        /// When it returns, if it does.
        back_ms: Option<u64>,
    },
    /// Remove the device when bulk OUT packet `packets + 1` arrives; add it back `back_ms`
    /// after that.
    UnplugAfter {
        /// Which brick (0-based).
        brick: usize,
        /// Packets the brick takes before it leaves.
        packets: u64,
        /// How long it stays away, if it returns.
        back_ms: Option<u64>,
    },
    /// Claiming the interface fails with EBUSY.
    Busy {
        /// Which brick (0-based).
        brick: usize,
    },
    /// Opening the device node fails with EACCES.
    Eacces {
        /// Which brick (0-based).
        brick: usize,
    },
    /// Bulk OUT packet `n` (1-based) stalls the OUT endpoint.
    Stall {
        /// Which brick (0-based).
        brick: usize,
        /// Which packet.
        n: u64,
    },
}

impl UsbFault {
    fn brick(&self) -> usize {
        match self {
            UsbFault::Unplug { brick, .. }
            | UsbFault::UnplugAfter { brick, .. }
            | UsbFault::Busy { brick }
            | UsbFault::Eacces { brick }
            | UsbFault::Stall { brick, .. } => *brick,
        }
    }
}

impl FromStr for UsbFault {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            format!(
                "bad usb fault {s:?}: expected [bN:]unplug@MS[:BACK_MS], [bN:]unplug-after@N[:BACK_MS], \
                 [bN:]busy, [bN:]eacces or [bN:]stall@N"
            )
        };
        let (brick, rest) = match s.split_once(':') {
            Some((b, rest)) if b.starts_with('b') => {
                let n: usize = b[1..].parse().map_err(|_| bad())?;
                if n == 0 {
                    return Err(bad());
                }
                (n - 1, rest)
            }
            _ => (0, s),
        };
        let num = |t: &str| t.parse::<u64>().map_err(|_| bad());
        match rest.split_once('@') {
            None if rest == "busy" => Ok(UsbFault::Busy { brick }),
            None if rest == "eacces" => Ok(UsbFault::Eacces { brick }),
            Some(("unplug", t)) => {
                let (at, back) = match t.split_once(':') {
                    Some((a, b)) => (num(a)?, Some(num(b)?)),
                    None => (num(t)?, None),
                };
                if back.is_some_and(|b| b <= at) {
                    return Err(format!(
                        "usb fault {s:?}: the brick must return after it leaves"
                    ));
                }
                Ok(UsbFault::Unplug {
                    brick,
                    at_ms: at,
                    back_ms: back,
                })
            }
            Some(("unplug-after", t)) => {
                let (packets, back_ms) = match t.split_once(':') {
                    Some((a, b)) => (num(a)?, Some(num(b)?)),
                    None => (num(t)?, None),
                };
                Ok(UsbFault::UnplugAfter {
                    brick,
                    packets,
                    back_ms,
                })
            }
            Some(("stall", n)) => Ok(UsbFault::Stall { brick, n: num(n)? }),
            _ => Err(bad()),
        }
    }
}

/// How to run the bus.
#[derive(Debug, Clone)]
pub struct UsbBusOptions {
    /// Bus faults.
    pub faults: Vec<UsbFault>,
    /// Transport timing (usb: 0.5–1 ms each way).
    pub link_model: LinkModelKind,
    /// Seed of the link model's jitter.
    pub seed: u64,
    /// How long a reap with nothing to return waits before EAGAIN (bounds libusb's spin).
    pub reap_wait: Duration,
    /// The python3 that has `gi` (the system one).
    pub python: PathBuf,
    /// Where to write the [`UsbBusReport`] as JSON.
    pub report: Option<PathBuf>,
}

/// What one brick did on the bus.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BrickReport {
    /// Its serial string (the Bluetooth address as 12 hex digits).
    pub serial: String,
    /// Its device node.
    pub devnode: String,
    /// Bulk OUT packets handed to the firmware.
    pub telegrams: u64,
    /// Replies put on the IN endpoint.
    pub replies: u64,
    /// The SETOUTPUTSTATE direct commands among the telegrams: this brick's motor command
    /// log, so a test with several bricks can tell whose run drove which motors.
    pub motor_commands: u64,
    /// Tacho counts of motors A, B, C at the end.
    pub tacho: [i32; 3],
    /// What the handler saw (claim, release, reset, stall, unplugged ...), in order.
    pub events: Vec<String>,
}

/// What a run on the bus did, and what it cost.
#[derive(Debug, Clone, serde::Serialize)]
pub struct UsbBusReport {
    /// Per brick.
    pub bricks: Vec<BrickReport>,
    /// Wall time from the command's start to its exit, s.
    pub wall_s: f64,
    /// CPU of the ioctl handler (python), s.
    pub handler_cpu_s: f64,
    /// CPU of the command (all its threads, libusb's polling included), s.
    pub command_cpu_s: f64,
    /// CPU of the serving loop (this process), s.
    pub bus_cpu_s: f64,
    /// REAPURBNDELAY calls answered with a URB and with EAGAIN.
    pub reaps: u64,
    /// Of those, how many found nothing.
    pub reaps_eagain: u64,
    /// The reap wait used, ms.
    pub reap_wait_ms: f64,
    /// The command's exit code (None: killed by a signal).
    pub exit_code: Option<i32>,
}

/// The LEGO firmware's device descriptor (FW d_usb.c:44-67): VID 0694, PID 0002, no
/// manufacturer or product string, serial string 1, one configuration.
const DEVICE_DESCRIPTOR: [u8; 18] = [
    0x12, 0x01, 0x00, 0x02, 0x00, 0x00, 0x00, 0x08, 0x94, 0x06, 0x02, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x01, 0x01,
];

/// Configuration 1 (FW d_usb.c:113-157): self-powered, one vendor-specific interface with a
/// bulk OUT endpoint 0x01 and a bulk IN endpoint 0x82 of 64 bytes each.
const CONFIG_DESCRIPTOR: [u8; 32] = [
    0x09, 0x02, 0x20, 0x00, 0x01, 0x01, 0x00, 0xC0, 0x00, // configuration
    0x09, 0x04, 0x00, 0x00, 0x02, 0xFF, 0xFF, 0xFF, 0x00, // interface 0
    0x07, 0x05, 0x01, 0x02, 0x40, 0x00, 0x00, // EP 1 OUT bulk 64
    0x07, 0x05, 0x82, 0x02, 0x40, 0x00, 0x00, // EP 2 IN bulk 64
];

/// String 0, the language list: US English only (FW d_usb.c:180-186).
const LANG_DESCRIPTOR: [u8; 4] = [0x04, 0x03, 0x09, 0x04];

/// The serial string as the firmware builds it from the Bluetooth address: 12 upper-case hex
/// digits (FW d_usb.c:247-270, `dUsbStoreBtAddress`).
pub fn serial_of(bt_address: &[u8; 6]) -> String {
    bt_address.iter().map(|b| format!("{b:02X}")).collect()
}

/// String descriptor 1: UTF-16LE of the serial, 0x1A bytes (FW d_usb.c:159-178).
fn serial_descriptor(serial: &str) -> Vec<u8> {
    let mut d = vec![0u8, 0x03];
    for c in serial.encode_utf16() {
        d.extend_from_slice(&c.to_le_bytes());
    }
    d[0] = d.len() as u8;
    d
}

/// Where brick `i` (0-based) sits: bus 1, port i+1, device address i+2 (1 is the root hub).
fn devnum(i: usize) -> usize {
    i + 2
}

/// One device in umockdev's record format: `P:` its sysfs path, `N:` its device node under
/// /dev, one `E:` line per udev property, one `A:` line per sysfs attribute (a value is the
/// attribute file's text, leading spaces included), and `H:` the binary `descriptors`
/// attribute in hex. Lines keep the order given.
fn umockdev_description(
    sysfs_path: &str,
    node: &str,
    properties: &[(&str, &dyn Display)],
    attributes: &[(&str, &dyn Display)],
    descriptors: &[u8],
) -> String {
    let mut out = format!("P: {sysfs_path}\nN: {node}\n");
    for (key, value) in properties {
        out.push_str(&format!("E: {key}={value}\n"));
    }
    for (key, value) in attributes {
        out.push_str(&format!("A: {key}={value}\n"));
    }
    out.push_str(&format!("H: descriptors={}\n", hex::encode(descriptors)));
    out
}

/// The umockdev description of brick `i`: the sysfs attributes libusb reads when it scans
/// (`busnum`, `devnum`, `speed`, `bConfigurationValue` and the binary `descriptors`, which
/// holds the device descriptor then the configuration) and the device node. `speed` is 12
/// (full speed, as the AT91SAM7S's UDP is); `bConfigurationValue=1` because the host
/// configured the device when it enumerated, so libusb does not send SETCONFIGURATION.
pub fn description(i: usize, serial: &str) -> String {
    let dev = devnum(i);
    let minor = dev - 1;
    let node = format!("bus/usb/001/{dev:03}");
    let mut descriptors = DEVICE_DESCRIPTOR.to_vec();
    descriptors.extend_from_slice(&CONFIG_DESCRIPTOR);
    umockdev_description(
        &format!("/devices/pci0000:00/0000:00:14.0/usb1/1-{}", i + 1),
        &node,
        &[
            ("DEVNAME", &format!("/dev/{node}")),
            ("DEVTYPE", &"usb_device"),
            ("DRIVER", &"usb"),
            ("PRODUCT", &"694/2/0"),
            ("TYPE", &"0/0/0"),
            ("BUSNUM", &"001"),
            ("DEVNUM", &format!("{dev:03}")),
            ("MAJOR", &189),
            ("MINOR", &minor),
            ("SUBSYSTEM", &"usb"),
            ("ID_SERIAL_SHORT", &serial),
        ],
        &[
            ("bConfigurationValue", &1),
            ("bDeviceClass", &"00"),
            ("bDeviceProtocol", &"00"),
            ("bDeviceSubClass", &"00"),
            ("bMaxPacketSize0", &8),
            ("bNumConfigurations", &1),
            ("bNumInterfaces", &" 1"),
            ("bcdDevice", &"0000"),
            ("bmAttributes", &"c0"),
            ("busnum", &1),
            ("devnum", &dev),
            ("dev", &format!("189:{minor}")),
            ("idProduct", &"0002"),
            ("idVendor", &"0694"),
            ("serial", &serial),
            ("speed", &12),
            ("version", &" 2.00"),
        ],
        &descriptors,
    )
}

/// The root hub's device descriptor (USB 2.0 hub class, 1d6b:0002, bcdDevice 6.06) and its
/// configuration: one hub interface with the interrupt IN status endpoint 0x81.
const ROOT_HUB_DESCRIPTORS: [u8; 43] = [
    0x12, 0x01, 0x00, 0x02, 0x09, 0x00, 0x01, 0x40, 0x6B, 0x1D, 0x02, 0x00, 0x06, 0x06, 0x03, 0x02,
    0x01, 0x01, // device
    0x09, 0x02, 0x19, 0x00, 0x01, 0x01, 0x00, 0xE0, 0x00, // configuration
    0x09, 0x04, 0x00, 0x00, 0x01, 0x09, 0x00, 0x00, 0x00, // interface 0
    0x07, 0x05, 0x81, 0x03, 0x04, 0x00, 0x0C, // EP 1 IN interrupt, 4 bytes
];

/// The bus's root hub (Linux's own 1d6b:0002, device 1): libusb refuses to start when
/// `/dev/bus/usb` is missing, which it would be while the only brick is unplugged; a real bus
/// always has its hub.
fn root_hub_description() -> String {
    umockdev_description(
        "/devices/pci0000:00/0000:00:14.0/usb1",
        "bus/usb/001/001",
        &[
            ("DEVNAME", &"/dev/bus/usb/001/001"),
            ("DEVTYPE", &"usb_device"),
            ("DRIVER", &"usb"),
            ("PRODUCT", &"1d6b/2/606"),
            ("BUSNUM", &"001"),
            ("DEVNUM", &"001"),
            ("MAJOR", &189),
            ("MINOR", &0),
            ("SUBSYSTEM", &"usb"),
        ],
        &[
            ("bConfigurationValue", &1),
            ("bDeviceClass", &"09"),
            ("bNumConfigurations", &1),
            ("busnum", &1),
            ("devnum", &1),
            ("dev", &"189:0"),
            ("idProduct", &"0002"),
            ("idVendor", &"1d6b"),
            ("speed", &480),
        ],
        &ROOT_HUB_DESCRIPTORS,
    )
}

fn brick_config(i: usize, serial: &str, faults: &[UsbFault]) -> serde_json::Value {
    let mine = || faults.iter().filter(move |f| f.brick() == i);
    let stall_at: Vec<u64> = mine()
        .filter_map(|f| match f {
            UsbFault::Stall { n, .. } => Some(*n),
            _ => None,
        })
        .collect();
    serde_json::json!({
        "serial": serial,
        "devnode": format!("/dev/bus/usb/001/{:03}", devnum(i)),
        "devnum": devnum(i),
        "syspath": format!("/sys/devices/pci0000:00/0000:00:14.0/usb1/1-{}", i + 1),
        "description": description(i, serial),
        "descriptors": {
            "1:0": hex::encode(DEVICE_DESCRIPTOR),
            "2:0": hex::encode(CONFIG_DESCRIPTOR),
            "3:0": hex::encode(LANG_DESCRIPTOR),
            "3:1": hex::encode(serial_descriptor(serial)),
        },
        "busy": mine().any(|f| matches!(f, UsbFault::Busy { .. })),
        "eacces": mine().any(|f| matches!(f, UsbFault::Eacces { .. })),
        "stall_at": stall_at,
    })
}

/// One frame from the handler.
enum FromHandler {
    Frame(u8, usize, Vec<u8>),
    Closed,
}

fn read_frames(mut out: impl Read, tx: mpsc::Sender<FromHandler>) {
    let mut head = [0u8; 4];
    loop {
        if out.read_exact(&mut head).is_err() {
            break;
        }
        let n = usize::from(u16::from_le_bytes([head[2], head[3]]));
        let mut payload = vec![0u8; n];
        if out.read_exact(&mut payload).is_err() {
            break;
        }
        if tx
            .send(FromHandler::Frame(head[0], usize::from(head[1]), payload))
            .is_err()
        {
            return;
        }
    }
    let _ = tx.send(FromHandler::Closed);
}

fn send_frame(stdin: &mut ChildStdin, kind: u8, brick: usize, payload: &[u8]) -> bool {
    let mut f = Vec::with_capacity(4 + payload.len());
    f.push(kind);
    f.push(brick as u8);
    f.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    f.extend_from_slice(payload);
    stdin.write_all(&f).and_then(|()| stdin.flush()).is_ok()
}

/// CPU seconds of this process (`self_`) and of its waited-for children, from /proc (USER_HZ
/// is 100 on Linux).
fn cpu_seconds() -> (f64, f64) {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return (0.0, 0.0);
    };
    // Fields after the ")" that closes the command name: state is field 3.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    let get = |field: usize| f.get(field - 3).copied().unwrap_or(0.0) / 100.0;
    (get(14) + get(15), get(16) + get(17))
}

struct Served {
    brick: VirtualBrick,
    model: LinkModel,
    present: bool,
    outgoing: VecDeque<(Duration, Vec<u8>)>,
    report: BrickReport,
}

struct Handler {
    child: Child,
    stdin: ChildStdin,
    rx: mpsc::Receiver<FromHandler>,
    _dir: tempfile::TempDir,
}

fn start_handler(
    opts: &UsbBusOptions,
    configs: Vec<serde_json::Value>,
) -> Result<(Handler, String), UsbBusError> {
    let failed = |what: &str| {
        let what = what.to_string();
        move |e: std::io::Error| UsbBusError::Failed(format!("{what}: {e}"))
    };
    let dir = tempfile::Builder::new()
        .prefix("nxt-usb-bus-")
        .tempdir()
        .map_err(failed("making a temporary directory"))?;
    let script = dir.path().join("usb-bus-handler.py");
    std::fs::write(&script, HANDLER).map_err(failed("writing the ioctl handler"))?;
    let config = dir.path().join("bus.json");
    let json = serde_json::json!({ "hub": root_hub_description(), "bricks": configs });
    std::fs::write(&config, json.to_string()).map_err(failed("writing the bus description"))?;
    let mut child = Command::new(&opts.python)
        .arg(&script)
        .arg(&config)
        .arg("--reap-wait-ms")
        .arg(format!("{}", opts.reap_wait.as_secs_f64() * 1000.0))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| {
            UsbBusError::Unavailable(format!(
                "cannot start {} for the umockdev ioctl handler: {e} (install python3-gi, gir1.2-umockdev-1.0 and umockdev)",
                opts.python.display()
            ))
        })?;
    let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
        return Err(UsbBusError::Failed(
            "the handler's pipes are missing".into(),
        ));
    };
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || read_frames(stdout, tx));
    let mut h = Handler {
        child,
        stdin,
        rx,
        _dir: dir,
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match h.rx.recv_timeout(left) {
            Ok(FromHandler::Frame(b'R', _, root)) => {
                return Ok((h, String::from_utf8_lossy(&root).into_owned()));
            }
            Ok(FromHandler::Frame(b'E', i, text)) => {
                tracing::debug!(brick = i + 1, "usb bus: {}", String::from_utf8_lossy(&text));
            }
            Ok(FromHandler::Frame(..)) => {}
            Ok(FromHandler::Closed) | Err(_) => {
                let _ = h.child.kill();
                let status = h.child.wait().ok().and_then(|s| s.code());
                return Err(if status == Some(HANDLER_NO_GI) {
                    UsbBusError::Unavailable(
                        "umockdev is not usable here: python3-gi or gir1.2-umockdev-1.0 is missing (apt-get install umockdev gir1.2-umockdev-1.0 python3-gi)".into(),
                    )
                } else {
                    UsbBusError::Failed(format!(
                        "the umockdev ioctl handler did not start (exit {status:?}; see its messages above)"
                    ))
                });
            }
        }
    }
}

fn preload_env() -> OsString {
    let mut v = OsString::from("libumockdev-preload.so.0");
    if let Some(old) = std::env::var_os("LD_PRELOAD").filter(|o| !o.is_empty()) {
        v.push(":");
        v.push(old);
    }
    v
}

fn spawn_command(command: &[OsString], root: &str, drop_dac: bool) -> Result<Child, UsbBusError> {
    let Some((prog, args)) = command.split_first() else {
        return Err(UsbBusError::BadOption(
            "no command to run on the bus: add -- CMD ARGS… (e.g. -- nxt-learn doctor --port usb)"
                .into(),
        ));
    };
    let mut cmd = Command::new(prog);
    cmd.args(args)
        .env("LD_PRELOAD", preload_env())
        .env("UMOCKDEV_DIR", root);
    if drop_dac {
        use std::os::unix::process::CommandExt;
        // SAFETY: prctl is async-signal-safe and touches only the forked child's own
        // capability bounding set; nothing is allocated between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                // CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH (linux/capability.h).
                for cap in [1u32, 2] {
                    if libc::prctl(libc::PR_CAPBSET_DROP, cap as libc::c_ulong, 0, 0, 0) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                Ok(())
            });
        }
    }
    cmd.spawn()
        .map_err(|e| UsbBusError::Failed(format!("cannot start {}: {e}", prog.to_string_lossy())))
}

/// Serve `bricks` on an emulated bus while `command` runs on it; returns the command's exit
/// code (`None`: killed by a signal) and what happened.
pub fn run(
    bricks: Vec<VirtualBrick>,
    command: &[OsString],
    opts: &UsbBusOptions,
    stop: &AtomicBool,
) -> Result<UsbBusReport, UsbBusError> {
    if command.is_empty() {
        return Err(UsbBusError::BadOption(
            "no command to run on the bus: add -- CMD ARGS… (e.g. -- nxt-learn doctor --port usb)"
                .into(),
        ));
    }
    if bricks.is_empty() || bricks.len() > 100 {
        return Err(UsbBusError::BadOption(format!(
            "{} bricks: give 1 to 100",
            bricks.len()
        )));
    }
    if let Some(f) = opts.faults.iter().find(|f| f.brick() >= bricks.len()) {
        return Err(UsbBusError::BadOption(format!(
            "usb fault {f:?} names brick {} of {}",
            f.brick() + 1,
            bricks.len()
        )));
    }
    let mut served: Vec<Served> = bricks
        .into_iter()
        .enumerate()
        .map(|(i, brick)| {
            let serial = serial_of(&brick.firmware().bt_address);
            Served {
                brick,
                model: LinkModel::new(opts.link_model, opts.seed.wrapping_add(i as u64)),
                present: true,
                outgoing: VecDeque::new(),
                report: BrickReport {
                    devnode: format!("/dev/bus/usb/001/{:03}", devnum(i)),
                    serial,
                    telegrams: 0,
                    motor_commands: 0,
                    replies: 0,
                    tacho: [0; 3],
                    events: Vec::new(),
                },
            }
        })
        .collect();
    for (i, s) in served.iter().enumerate() {
        if served[..i]
            .iter()
            .any(|o| o.report.serial == s.report.serial)
        {
            return Err(UsbBusError::BadOption(format!(
                "two bricks drew the serial {}: pick another --seed",
                s.report.serial
            )));
        }
    }
    let configs = served
        .iter()
        .enumerate()
        .map(|(i, s)| brick_config(i, &s.report.serial, &opts.faults))
        .collect();
    let (mut handler, root) = start_handler(opts, configs)?;
    for s in &served {
        tracing::info!(serial = %s.report.serial, devnode = %s.report.devnode, "virtual NXT on the emulated usb bus");
    }
    let drop_dac = opts.faults.iter().any(|f| matches!(f, UsbFault::Eacces { .. }))
        // SAFETY: geteuid(2) cannot fail and touches no memory.
        && unsafe { libc::geteuid() } == 0;
    let mut child = match spawn_command(command, &root, drop_dac) {
        Ok(c) => c,
        Err(e) => {
            let _ = send_frame(&mut handler.stdin, b'Q', 0, &[]);
            let _ = handler.child.wait();
            return Err(e);
        }
    };
    // Unplug and re-plug events, in time order: (ms, brick, plug back in?).
    let mut schedule: Vec<(u64, usize, bool)> = Vec::new();
    for f in &opts.faults {
        if let UsbFault::Unplug {
            brick,
            at_ms,
            back_ms,
        } = f
        {
            schedule.push((*at_ms, *brick, false));
            if let Some(b) = back_ms {
                schedule.push((*b, *brick, true));
            }
        }
    }
    schedule.sort();
    let mut schedule: VecDeque<_> = schedule.into();
    // The traffic-tied unplugs still to come: (brick, packets before it leaves, back after ms).
    let mut after_packets: Vec<(usize, u64, Option<u64>)> = opts
        .faults
        .iter()
        .filter_map(|f| match f {
            UsbFault::UnplugAfter {
                brick,
                packets,
                back_ms,
            } => Some((*brick, *packets, *back_ms)),
            _ => None,
        })
        .collect();
    let mut stats = serde_json::Value::Null;
    let start = Instant::now();
    let mut signalled = false;
    let status = loop {
        let now = start.elapsed();
        if let Ok(Some(status)) = child.try_wait() {
            break status;
        }
        if stop.load(Ordering::Relaxed) && !signalled {
            // Pass SIGTERM on so the command saves and stops the motors itself.
            // SAFETY: kill(2) on our own child's pid; no memory is touched.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
            }
            signalled = true;
        }
        while schedule
            .front()
            .is_some_and(|(ms, _, _)| Duration::from_millis(*ms) <= now)
        {
            let Some((_, i, back)) = schedule.pop_front() else {
                break;
            };
            let s = &mut served[i];
            s.present = back;
            s.outgoing.clear();
            tracing::warn!(serial = %s.report.serial, "usb bus: brick {}", if back { "plugged back in" } else { "unplugged" });
            if !send_frame(&mut handler.stdin, if back { b'P' } else { b'U' }, i, &[]) {
                return Err(UsbBusError::Failed("the ioctl handler went away".into()));
            }
        }
        let mut wait = Duration::from_millis(20);
        for (i, s) in served.iter_mut().enumerate() {
            s.brick.run_until(now);
            while let Some((produced, _, reply)) = s.brick.poll_reply() {
                if !s.present {
                    continue;
                }
                let mut due = produced + Duration::from_millis(1) + s.model.reply_delay();
                if let Some((last, _)) = s.outgoing.back() {
                    due = due.max(*last);
                }
                s.outgoing.push_back((due, reply));
            }
            while s.outgoing.front().is_some_and(|(due, _)| *due <= now) {
                let Some((_, reply)) = s.outgoing.pop_front() else {
                    break;
                };
                s.report.replies += 1;
                if !send_frame(&mut handler.stdin, b'I', i, &reply) {
                    return Err(UsbBusError::Failed("the ioctl handler went away".into()));
                }
            }
            if let Some((due, _)) = s.outgoing.front() {
                wait = wait.min(due.saturating_sub(now));
            }
            if s.brick.pending(Interface::Usb) > 0 {
                wait = wait.min(Duration::from_millis(1));
            }
        }
        if let Some((ms, _, _)) = schedule.front() {
            wait = wait.min(Duration::from_millis(*ms).saturating_sub(now));
        }
        match handler.rx.recv_timeout(wait) {
            Ok(FromHandler::Frame(b'O', i, packet)) if i < served.len() => {
                let s = &mut served[i];
                let at = start.elapsed();
                if let Some(k) = after_packets
                    .iter()
                    .position(|&(b, n, _)| b == i && s.present && s.report.telegrams >= n)
                {
                    let (_, _, back) = after_packets.swap_remove(k);
                    s.present = false;
                    s.outgoing.clear();
                    tracing::warn!(serial = %s.report.serial, "usb bus: brick unplugged after {} packets", s.report.telegrams);
                    if !send_frame(&mut handler.stdin, b'U', i, &[]) {
                        return Err(UsbBusError::Failed("the ioctl handler went away".into()));
                    }
                    if let Some(ms) = back {
                        let due = (at + Duration::from_millis(ms)).as_millis() as u64;
                        let pos = schedule.partition_point(|(t, _, _)| *t <= due);
                        schedule.insert(pos, (due, i, true));
                    }
                    continue;
                }
                // The host controller splits a longer transfer into 64-byte packets, and the
                // firmware takes each packet as one telegram.
                for chunk in packet.chunks(PACKET) {
                    s.report.telegrams += 1;
                    if chunk.len() >= 2 && chunk[0] & 0x7f == 0x00 && chunk[1] == 0x04 {
                        s.report.motor_commands += 1;
                    }
                    let arrive = s.model.arrival(s.brick.now().max(at));
                    s.brick.receive(arrive, Interface::Usb, chunk.to_vec());
                }
            }
            Ok(FromHandler::Frame(b'E', i, text)) => {
                let text = String::from_utf8_lossy(&text).into_owned();
                tracing::debug!(brick = i + 1, "usb bus: {text}");
                if let Some(s) = served.get_mut(i) {
                    s.report.events.push(text);
                }
            }
            Ok(FromHandler::Frame(..)) | Err(mpsc::RecvTimeoutError::Timeout) => {}
            Ok(FromHandler::Closed) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(UsbBusError::Failed(
                    "the umockdev ioctl handler exited while the command ran".into(),
                ));
            }
        }
    };
    let wall_s = start.elapsed().as_secs_f64();
    let _ = send_frame(&mut handler.stdin, b'Q', 0, &[]);
    let deadline = Instant::now() + Duration::from_secs(5);
    while let Ok(frame) = handler
        .rx
        .recv_timeout(deadline.saturating_duration_since(Instant::now()))
    {
        match frame {
            FromHandler::Frame(b'S', _, json) => {
                stats = serde_json::from_slice(&json).unwrap_or(serde_json::Value::Null);
            }
            FromHandler::Frame(b'E', i, text) => {
                if let Some(s) = served.get_mut(i) {
                    s.report
                        .events
                        .push(String::from_utf8_lossy(&text).into_owned());
                }
            }
            FromHandler::Frame(..) => {}
            FromHandler::Closed => break,
        }
    }
    if handler.child.try_wait().ok().flatten().is_none() {
        let _ = handler.child.kill();
    }
    let _ = handler.child.wait();
    let (bus_cpu_s, children_cpu_s) = cpu_seconds();
    let num = |k: &str| stats.get(k).and_then(|v| v.as_f64()).unwrap_or(0.0);
    let handler_cpu_s = num("cpu_s");
    let reaps_eagain = num("reap_eagain") as u64;
    let report = UsbBusReport {
        bricks: served
            .into_iter()
            .map(|s| {
                let mut r = s.report;
                for p in 0..3u8 {
                    r.tacho[usize::from(p)] = s.brick.motor_state(p).tacho_count;
                }
                r
            })
            .collect(),
        wall_s,
        handler_cpu_s,
        command_cpu_s: (children_cpu_s - handler_cpu_s).max(0.0),
        bus_cpu_s,
        reaps: reaps_eagain + num("reap_urb") as u64,
        reaps_eagain,
        reap_wait_ms: opts.reap_wait.as_secs_f64() * 1000.0,
        exit_code: status.code(),
    };
    if let Some(path) = &opts.report {
        let json = serde_json::to_string_pretty(&report)
            .map_err(|e| UsbBusError::Failed(format!("encoding the bus report: {e}")))?;
        std::fs::write(path, json).map_err(|e| {
            UsbBusError::Failed(format!("writing the bus report {}: {e}", path.display()))
        })?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_parse_with_and_without_a_brick() {
        assert_eq!(
            "unplug@3000:5000".parse::<UsbFault>(),
            Ok(UsbFault::Unplug {
                brick: 0,
                at_ms: 3000,
                back_ms: Some(5000)
            })
        );
        assert_eq!(
            "b2:busy".parse::<UsbFault>(),
            Ok(UsbFault::Busy { brick: 1 })
        );
        assert_eq!(
            "stall@7".parse::<UsbFault>(),
            Ok(UsbFault::Stall { brick: 0, n: 7 })
        );
        assert!("unplug@5000:3000".parse::<UsbFault>().is_err());
        assert_eq!(
            "b2:unplug-after@40:1500".parse::<UsbFault>(),
            Ok(UsbFault::UnplugAfter {
                brick: 1,
                packets: 40,
                back_ms: Some(1500)
            })
        );
        assert!("unplug-after@x".parse::<UsbFault>().is_err());
        assert!("b0:busy".parse::<UsbFault>().is_err());
        assert!("wobble".parse::<UsbFault>().is_err());
    }

    #[test]
    fn the_serial_is_the_firmwares_hex_of_the_address() {
        let s = serial_of(&[0x00, 0x16, 0x53, 0x0A, 0xBC, 0x01]);
        assert_eq!(s, "0016530ABC01");
        let d = serial_descriptor(&s);
        assert_eq!(d.len(), 0x1A);
        assert_eq!(&d[..4], &[0x1A, 0x03, b'0', 0]);
    }

    /// The records as umockdev files, byte for byte: libusb and umockdev read exactly this
    /// text (brick 1 is node 003, devnum 3, and its `descriptors` start with the LEGO device
    /// descriptor), so a change here is a change of what the host sees on the bus.
    #[test]
    fn both_descriptions_keep_their_exact_text() {
        assert_eq!(
            description(1, "001653000001"),
            include_str!("testdata/brick-2.umockdev")
        );
        assert_eq!(
            root_hub_description(),
            include_str!("testdata/root-hub.umockdev")
        );
    }
}
