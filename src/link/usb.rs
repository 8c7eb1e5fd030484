//! The USB link: an NXT on the bus (LEGO VID 0x0694, PID 0x0002) through libusb (`rusb`).
//!
//! Owns finding the brick (optionally by its serial string, which is its Bluetooth address),
//! claiming interface 0 and moving one telegram per bulk transfer: OUT on endpoint 0x01, IN on
//! 0x82, at most 64 bytes, no length prefix (protocol reference Part I §1, §6). Every transfer
//! has the caller's timeout. Typed operations are [`crate::brick`]'s; setup hints for people
//! (udev rule, `--port sim`) are spelled in the errors because they are the only thing a user
//! can act on, and `nxt-learn doctor` adds the rest.
//!
//! Key type: [`UsbLink`]. [`list`] feeds `nxt-learn list`; it claims and releases each brick's
//! interface, because opening succeeds while another program holds it and only claiming tells.
//! A busy error names the process holding the device node when `/proc` shows one. A stalled
//! endpoint is cleared before the (transient) error goes up, since a halt outlives reopening.
//! `tests/usb_emulated.rs` drives all of this through libusb on an emulated bus
//! ([`crate::sim::usb_bus`]).
//!
//! Why a private `rusb::Context`: the global context (`rusb::devices()`) panics where libusb
//! cannot initialise (containers without `/dev/bus/usb`); `Context::new()` returns an error we
//! can turn into "libusb could not start: …".
//!
//! Blocking: transfers block the calling thread for up to the timeout. nxt-learn's loop runs on
//! its own thread with no async runtime, so nothing else stalls.

use std::time::{Duration, Instant};

use rusb::UsbContext;

use super::{expects_reply, Link, LinkError, LinkKind, OpenOptions};

/// LEGO's USB vendor id.
pub const VENDOR_ID: u16 = 0x0694;
/// The NXT's product id.
pub const PRODUCT_ID: u16 = 0x0002;
/// The vendor-specific interface carrying direct commands.
const INTERFACE: u8 = 0;
/// Bulk OUT endpoint (host → brick).
const EP_OUT: u8 = 0x01;
/// Bulk IN endpoint (brick → host).
const EP_IN: u8 = 0x82;
/// The endpoint and the firmware's USB buffer are 64 bytes.
const PACKET: usize = 64;

/// The message for "no brick on the bus".
pub const NOT_FOUND_HINT: &str =
    "no NXT on USB (is it on and plugged in? try --port sim to run without a robot)";
/// The message for "the OS refused to open the brick".
pub const PERMISSION_HINT: &str =
    "permission denied — install the udev rule: scripts/install-udev-rule";

/// Whether an NXT seen on the bus can be opened by this user.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case", tag = "access", content = "detail")]
pub enum Access {
    /// Opened fine.
    Accessible,
    /// The OS refused (install the udev rule).
    PermissionDenied,
    /// Another program holds the interface.
    Busy,
    /// Opening failed otherwise.
    Error(String),
}

/// One NXT seen on the USB bus.
#[derive(Debug, Clone, serde::Serialize)]
pub struct UsbBrick {
    /// USB bus number.
    pub bus: u8,
    /// Device address on that bus.
    pub address: u8,
    /// The serial string (the brick's Bluetooth address), when it could be read.
    pub serial: Option<String>,
    /// Whether we can open it.
    pub access: Access,
}

impl UsbBrick {
    /// The `--port` string that selects this brick.
    pub fn selector(&self) -> String {
        match &self.serial {
            Some(s) => format!("usb:{s}"),
            None => "usb".to_string(),
        }
    }
}

/// A claimed NXT on USB.
pub struct UsbLink {
    handle: rusb::DeviceHandle<rusb::Context>,
    serial: Option<String>,
    timeout: Duration,
}

impl std::fmt::Debug for UsbLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UsbLink")
            .field("serial", &self.serial)
            .field("timeout", &self.timeout)
            .finish()
    }
}

fn context() -> Result<rusb::Context, LinkError> {
    rusb::Context::new().map_err(|e| {
        LinkError::Usb(format!(
            "libusb could not start: {e} (no USB access here? try --port sim to run without a robot)"
        ))
    })
}

fn is_nxt(device: &rusb::Device<rusb::Context>) -> bool {
    device
        .device_descriptor()
        .map(|d| d.vendor_id() == VENDOR_ID && d.product_id() == PRODUCT_ID)
        .unwrap_or(false)
}

fn serial_of(handle: &rusb::DeviceHandle<rusb::Context>) -> Option<String> {
    let desc = handle.device().device_descriptor().ok()?;
    handle
        .read_serial_number_string_ascii(&desc)
        .ok()
        .map(|s| s.trim_end_matches('\0').to_string())
}

/// The usbfs node of a device, as libusb opens it.
fn devnode(bus: u8, address: u8) -> String {
    format!("/dev/bus/usb/{bus:03}/{address:03}")
}

/// The processes (other than this one) that hold the device node open, as "name (pid N)",
/// from `/proc/*/fd` (Linux). Only the processes this user may inspect are seen, so an empty
/// list does not prove the interface is free. Under umockdev (`UMOCKDEV_DIR` set) the node
/// lives below the testbed root, so that path counts too.
fn holders(bus: u8, address: u8) -> Vec<String> {
    let node = devnode(bus, address);
    let mut paths = vec![std::path::PathBuf::from(&node)];
    if let Some(root) = std::env::var_os("UMOCKDEV_DIR") {
        paths.push(std::path::Path::new(&root).join(node.trim_start_matches('/')));
    }
    let me = std::process::id().to_string();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for p in procs.flatten() {
        let pid = p.file_name().to_string_lossy().into_owned();
        if pid == me || !pid.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else {
            continue;
        };
        let holds = fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|t| paths.contains(&t)));
        if holds {
            let name = std::fs::read_to_string(p.path().join("comm")).unwrap_or_default();
            found.push(format!("{} (pid {pid})", name.trim()));
        }
    }
    found
}

/// The "busy" message: who holds the brick when we can see it, else who usually does.
fn busy_message(what: &str, device: Option<(u8, u8)>) -> String {
    let held = device.map(|(b, a)| (devnode(b, a), holders(b, a)));
    match held {
        Some((node, h)) if !h.is_empty() => format!(
            "the NXT on USB is in use by another program ({what}): {node} is held by {}; close it and retry",
            h.join(", ")
        ),
        _ => format!(
            "the NXT on USB is in use by another program ({what}): another nxt-learn, nxt-python, BricxCC/NeXTTool or NXT-G may hold it (no process of this user has it open); close it and retry"
        ),
    }
}

/// Map a libusb error met while opening or claiming to a link error that says what to do.
/// `device` (bus, address) lets a busy error name the program holding the brick.
fn open_error(e: rusb::Error, what: &str, device: Option<(u8, u8)>) -> LinkError {
    match e {
        rusb::Error::Access => LinkError::PermissionDenied(PERMISSION_HINT.to_string()),
        rusb::Error::Busy => LinkError::Busy(busy_message(what, device)),
        rusb::Error::NoDevice => LinkError::Disconnected(format!("the NXT went away ({what})")),
        e => LinkError::Usb(format!("{what}: {e}")),
    }
}

/// Map a libusb error during a transfer.
fn transfer_error(e: rusb::Error, timeout: Duration, what: &str) -> LinkError {
    match e {
        rusb::Error::Timeout => LinkError::Timeout {
            timeout,
            what: what.to_string(),
        },
        rusb::Error::NoDevice | rusb::Error::Io | rusb::Error::Pipe => {
            LinkError::Disconnected(format!("usb {what}: {e} (unplugged or switched off?)"))
        }
        e => LinkError::Usb(format!("{what}: {e}")),
    }
}

/// Every NXT on the bus with whether it can be opened. An empty list is not an error; a libusb
/// that cannot start is.
pub fn list() -> Result<Vec<UsbBrick>, LinkError> {
    let ctx = context()?;
    let devices = ctx
        .devices()
        .map_err(|e| LinkError::Usb(format!("listing usb devices: {e}")))?;
    let mut found = Vec::new();
    for device in devices.iter().filter(is_nxt) {
        let (serial, access) = match device.open() {
            // Opening works while another program has the interface; only claiming tells.
            Ok(h) => match h.claim_interface(INTERFACE) {
                Ok(()) => {
                    let _ = h.release_interface(INTERFACE);
                    (serial_of(&h), Access::Accessible)
                }
                Err(rusb::Error::Busy) => (serial_of(&h), Access::Busy),
                Err(e) => (serial_of(&h), Access::Error(e.to_string())),
            },
            Err(rusb::Error::Access) => (None, Access::PermissionDenied),
            Err(rusb::Error::Busy) => (None, Access::Busy),
            Err(e) => (None, Access::Error(e.to_string())),
        };
        found.push(UsbBrick {
            bus: device.bus_number(),
            address: device.address(),
            serial,
            access,
        });
    }
    Ok(found)
}

/// Open the first NXT on USB, or the one whose serial string is `serial` (case-insensitive,
/// with or without colons).
pub fn open(serial: Option<&str>, opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    let ctx = context()?;
    let devices = ctx
        .devices()
        .map_err(|e| LinkError::Usb(format!("listing usb devices: {e}")))?;
    let mut first_error = None;
    let mut seen = Vec::new();
    for device in devices.iter().filter(is_nxt) {
        let at = Some((device.bus_number(), device.address()));
        let handle = match device.open() {
            Ok(h) => h,
            Err(e) => {
                first_error.get_or_insert(open_error(e, "opening the device", at));
                continue;
            }
        };
        let found = serial_of(&handle);
        if let Some(want) = serial {
            let matches = found.as_deref().is_some_and(|f| same_serial(f, want));
            if !matches {
                seen.push(found.unwrap_or_else(|| "?".into()));
                continue;
            }
        }
        // The brick has one configuration; an unconfigured device (seen on some hosts) needs
        // it set before the interface can be claimed.
        if handle.active_configuration().ok() == Some(0) {
            let _ = handle.set_active_configuration(1);
        }
        handle
            .claim_interface(INTERFACE)
            .map_err(|e| open_error(e, "claiming interface 0", at))?;
        tracing::info!(serial = ?found, "opened NXT on usb");
        return Ok(Box::new(UsbLink {
            handle,
            serial: found,
            timeout: opts.timeout,
        }));
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    match serial {
        Some(want) if !seen.is_empty() => Err(LinkError::NotFound(format!(
            "no NXT on USB with serial {want} (found {}; run `nxt-learn list`)",
            seen.join(", ")
        ))),
        _ => Err(LinkError::NotFound(NOT_FOUND_HINT.to_string())),
    }
}

/// Serial strings compare as hex digits only: "00:16:53:0A:0B:0C" matches "0016530a0b0c".
fn same_serial(a: &str, b: &str) -> bool {
    let norm = |s: &str| {
        s.chars()
            .filter(|c| c.is_ascii_hexdigit())
            .map(|c| c.to_ascii_lowercase())
            .collect::<String>()
    };
    norm(a) == norm(b)
}

impl UsbLink {
    /// A failed transfer as a link error. A stalled endpoint stays halted until the host
    /// clears it, across reopening too, so clear it here: the reconnect that follows the
    /// (transient) error then finds a working brick.
    fn transfer_failed(&mut self, e: rusb::Error, ep: u8, what: &str) -> LinkError {
        if e == rusb::Error::Pipe {
            let cleared = self.handle.clear_halt(ep);
            tracing::warn!(
                ?cleared,
                "usb endpoint 0x{ep:02X} stalled; cleared the halt"
            );
            return LinkError::Disconnected(format!(
                "usb {what}: endpoint 0x{ep:02X} stalled ({})",
                match cleared {
                    Ok(()) => "halt cleared".to_string(),
                    Err(c) => format!("clearing the halt failed: {c}"),
                }
            ));
        }
        transfer_error(e, self.timeout, what)
    }

    fn send(&mut self, telegram: &[u8]) -> Result<(), LinkError> {
        if telegram.len() > PACKET {
            return Err(LinkError::Garbled(format!(
                "telegram of {} bytes does not fit a 64-byte usb packet",
                telegram.len()
            )));
        }
        let n = self
            .handle
            .write_bulk(EP_OUT, telegram, self.timeout)
            .map_err(|e| self.transfer_failed(e, EP_OUT, "sending"))?;
        if n != telegram.len() {
            return Err(LinkError::Garbled(format!(
                "usb wrote {n} of {} bytes",
                telegram.len()
            )));
        }
        Ok(())
    }

    /// Read IN packets until the reply to `opcode` arrives or the deadline passes. A stale
    /// reply (to an earlier request whose reply came late) is skipped with a warning.
    fn receive(&mut self, opcode: u8) -> Result<Vec<u8>, LinkError> {
        let deadline = Instant::now() + self.timeout;
        let mut buf = [0u8; PACKET];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(LinkError::Timeout {
                    timeout: self.timeout,
                    what: format!("usb reply to opcode 0x{opcode:02X}"),
                });
            }
            let n = self.handle.read_bulk(EP_IN, &mut buf, left).map_err(|e| {
                self.transfer_failed(e, EP_IN, &format!("reply to opcode 0x{opcode:02X}"))
            })?;
            let reply = &buf[..n];
            if reply.len() >= 2 && reply[0] == 0x02 && reply[1] == opcode {
                return Ok(reply.to_vec());
            }
            tracing::warn!(
                got = %hex::encode(reply),
                "skipping a usb packet that is not the reply to opcode 0x{opcode:02X}"
            );
        }
    }
}

impl Link for UsbLink {
    fn exchange(&mut self, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        self.send(telegram)?;
        if !expects_reply(telegram) {
            return Ok(None);
        }
        let opcode = telegram.get(1).copied().unwrap_or(0);
        self.receive(opcode).map(Some)
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Usb
    }

    fn describe(&self) -> String {
        match &self.serial {
            Some(s) => format!("usb {s}"),
            None => "usb".to_string(),
        }
    }
}

impl Drop for UsbLink {
    fn drop(&mut self) {
        let _ = self.handle.release_interface(INTERFACE);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serials_compare_by_hex_digits() {
        assert!(same_serial("00:16:53:0A:0B:0C", "0016530a0b0c"));
        assert!(!same_serial("00:16:53:0A:0B:0C", "0016530a0b0d"));
    }

    #[test]
    fn permission_error_points_at_the_udev_rule() {
        let e = open_error(rusb::Error::Access, "opening", None);
        assert!(e.to_string().contains("scripts/install-udev-rule"));
        assert!(matches!(e, LinkError::PermissionDenied(_)));
    }

    #[test]
    fn busy_error_says_who_may_hold_the_brick() {
        let e = open_error(rusb::Error::Busy, "claiming interface 0", None);
        assert!(matches!(e, LinkError::Busy(_)));
        assert!(e.to_string().contains("nxt-python"), "{e}");
    }

    #[test]
    fn timeouts_are_transient() {
        let e = transfer_error(rusb::Error::Timeout, Duration::from_millis(500), "reading");
        assert!(e.is_transient());
    }
}
