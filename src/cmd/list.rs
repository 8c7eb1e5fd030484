//! `nxt-learn list`: the bricks this machine can see — NXTs on USB (accessible or permission
//! denied) and serial devices that may be a paired NXT (`/dev/rfcomm*`, `/dev/tty.NXT*`; on
//! Windows the COM ports `serialport::available_ports` reports, the Bluetooth ones marked).
//! Nothing is sent to any device; a USB brick is only opened to read its serial string.
//!
//! Windows: serialport's enumeration (SetupAPI) types a port as USB or "unknown", never as
//! Bluetooth, so the Bluetooth serial ports are found in the registry instead: Windows
//! enumerates them under `HKLM\SYSTEM\CurrentControlSet\Enum\BTHENUM`, one key per port with
//! its `Device Parameters\PortName`, and the instance name of an *outgoing* port (the one to
//! connect to a paired device with) carries the remote device's address, e.g.
//! `8&2a6f3c7d&0&001653AABBCC_C00000000`; an incoming port has twelve zeros there.

use std::process::ExitCode;

use nxt_learn::link::{bluetooth, usb};

/// Options of `nxt-learn list`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print one JSON object instead of the list.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, serde::Serialize)]
struct Listing {
    usb: Vec<usb::UsbBrick>,
    /// Set when libusb could not start (the USB list is then empty, not "no brick").
    #[serde(skip_serializing_if = "Option::is_none")]
    usb_error: Option<String>,
    serial: Vec<String>,
    /// Windows: what is known of each COM port in `serial` (the same order).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    serial_ports: Vec<ComPort>,
    /// Windows: set when the COM ports could not be listed.
    #[serde(skip_serializing_if = "Option::is_none")]
    serial_error: Option<String>,
}

/// A COM port and how it is attached.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
struct ComPort {
    port: String,
    /// `bluetooth`, `usb`, `pci` or `unknown`.
    kind: &'static str,
    /// Bluetooth: the remote device's address, for an outgoing port.
    #[serde(skip_serializing_if = "Option::is_none")]
    address: Option<String>,
    /// Bluetooth: an incoming port (other devices connect to this PC); not for the brick.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    incoming: bool,
}

/// LEGO's Bluetooth address prefix (OUI), which every NXT has.
const LEGO_OUI: &str = "00:16:53";

/// The Bluetooth address in a BTHENUM instance name (`…&0&001653AABBCC_C00000000`), and
/// whether it is an outgoing port; `None` when the name has no address field.
// Used on Windows only, but tested everywhere.
#[cfg_attr(not(windows), allow(dead_code))]
fn bthenum_address(instance: &str) -> Option<(String, bool)> {
    let last = instance.rsplit('&').next()?;
    let hex = last.split('_').next()?;
    if hex.len() != 12 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    if hex.bytes().all(|b| b == b'0') {
        return Some((String::new(), false));
    }
    let pairs: Vec<String> = (0..6)
        .map(|i| hex[2 * i..2 * i + 2].to_ascii_uppercase())
        .collect();
    Some((pairs.join(":"), true))
}

/// Merge serialport's ports with the Bluetooth ones from the registry (`(port, instance)`).
#[cfg_attr(not(windows), allow(dead_code))]
fn com_ports(
    ports: Vec<serialport::SerialPortInfo>,
    bluetooth: &[(String, String)],
) -> Vec<ComPort> {
    let mut out: Vec<ComPort> = ports
        .into_iter()
        .map(|p| {
            let bt = bluetooth
                .iter()
                .find(|(name, _)| name.eq_ignore_ascii_case(&p.port_name));
            let (kind, address, incoming) = match (bt, p.port_type) {
                (Some((_, instance)), _) => match bthenum_address(instance) {
                    Some((a, true)) => ("bluetooth", Some(a), false),
                    Some((_, false)) => ("bluetooth", None, true),
                    None => ("bluetooth", None, false),
                },
                (None, serialport::SerialPortType::BluetoothPort) => ("bluetooth", None, false),
                (None, serialport::SerialPortType::UsbPort(_)) => ("usb", None, false),
                (None, serialport::SerialPortType::PciPort) => ("pci", None, false),
                (None, serialport::SerialPortType::Unknown) => ("unknown", None, false),
            };
            ComPort {
                port: p.port_name,
                kind,
                address,
                incoming,
            }
        })
        .collect();
    // Outgoing Bluetooth ports first (one of them is the brick's), then by number.
    out.sort_by_key(|c| {
        let digits: String = c.port.chars().filter(|ch| ch.is_ascii_digit()).collect();
        (
            c.kind != "bluetooth" || c.incoming,
            digits.parse::<u32>().unwrap_or(u32::MAX),
            c.port.clone(),
        )
    });
    out
}

/// The Bluetooth serial ports Windows has enumerated, as `(port name, instance name)`.
#[cfg(windows)]
fn registry_bluetooth_ports() -> Vec<(String, String)> {
    use winreg::enums::HKEY_LOCAL_MACHINE;
    let mut found = Vec::new();
    let Ok(bthenum) = winreg::RegKey::predef(HKEY_LOCAL_MACHINE)
        .open_subkey(r"SYSTEM\CurrentControlSet\Enum\BTHENUM")
    else {
        return found;
    };
    for device in bthenum.enum_keys().filter_map(Result::ok) {
        let Ok(dev_key) = bthenum.open_subkey(&device) else {
            continue;
        };
        for instance in dev_key.enum_keys().filter_map(Result::ok) {
            let port: Option<String> = dev_key
                .open_subkey(format!(r"{instance}\Device Parameters"))
                .and_then(|k| k.get_value("PortName"))
                .ok();
            if let Some(port) = port {
                found.push((port, instance));
            }
        }
    }
    found
}

/// COM ports on Windows.
#[cfg(windows)]
fn windows_ports() -> (Vec<ComPort>, Option<String>) {
    match serialport::available_ports() {
        Ok(p) => (com_ports(p, &registry_bluetooth_ports()), None),
        Err(e) => (Vec::new(), Some(e.to_string())),
    }
}

/// Run `nxt-learn list`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (usb, usb_error) = match usb::list() {
        Ok(v) => (v, None),
        Err(e) => (Vec::new(), Some(e.to_string())),
    };
    #[cfg(windows)]
    let (serial_ports, serial_error) = windows_ports();
    #[cfg(not(windows))]
    let (serial_ports, serial_error): (Vec<ComPort>, Option<String>) = (Vec::new(), None);
    let serial = if cfg!(windows) {
        serial_ports.iter().map(|c| c.port.clone()).collect()
    } else {
        bluetooth::candidates()
            .iter()
            .map(|p| p.display().to_string())
            .collect()
    };
    let listing = Listing {
        usb,
        usb_error,
        serial,
        serial_ports,
        serial_error,
    };
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&listing)?)?;
    } else {
        out!("{}", render(&listing))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn render(l: &Listing) -> String {
    let mut out = String::from("USB:\n");
    if let Some(e) = &l.usb_error {
        out.push_str(&format!("  (not checked: {e})\n"));
    } else if l.usb.is_empty() {
        out.push_str("  no NXT on USB (is it on and plugged in?)\n");
    }
    for b in &l.usb {
        let access = match &b.access {
            usb::Access::Accessible => "accessible".to_string(),
            usb::Access::PermissionDenied => {
                "permission denied — install the udev rule: scripts/install-udev-rule".to_string()
            }
            usb::Access::Busy => "busy (another program has it)".to_string(),
            usb::Access::Error(e) => format!("cannot open: {e}"),
        };
        out.push_str(&format!(
            "  --port {:<24} bus {:03} device {:03}  {access}\n",
            b.selector(),
            b.bus,
            b.address
        ));
    }
    out.push_str("Bluetooth / serial:\n");
    if let Some(e) = &l.serial_error {
        out.push_str(&format!("  (COM ports not listed: {e})\n"));
    }
    if l.serial.is_empty() {
        out.push_str(
            "  no candidate devices (pair the brick, then `sudo rfcomm bind 0 <address>` on Linux; on Windows use its COM port: --port COM5)\n",
        );
    }
    for (i, p) in l.serial.iter().enumerate() {
        match l.serial_ports.get(i) {
            Some(c) => out.push_str(&format!("  --port {:<8}{}\n", c.port, describe(c))),
            None => out.push_str(&format!("  --port bt:{p}\n")),
        }
    }
    out.push_str("Virtual brick (always available):\n  --port sim\n");
    out
}

/// How a COM port is attached, in words.
fn describe(c: &ComPort) -> String {
    match (c.kind, &c.address) {
        ("bluetooth", Some(a)) if a.starts_with(LEGO_OUI) => {
            format!("Bluetooth, outgoing, to {a} (a LEGO device: likely the NXT)")
        }
        ("bluetooth", Some(a)) => format!("Bluetooth, outgoing, to {a}"),
        ("bluetooth", None) if c.incoming => {
            "Bluetooth, incoming (for devices that connect to this PC; not the brick's)".into()
        }
        ("bluetooth", None) => "Bluetooth".into(),
        ("usb", _) => "USB serial adapter (not an NXT: the NXT's USB is --port usb)".into(),
        ("pci", _) => "built-in serial port".into(),
        _ => "serial port".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_listing_still_says_what_to_do() {
        let text = render(&Listing {
            usb: Vec::new(),
            usb_error: Some("usb: libusb could not start".into()),
            serial: Vec::new(),
            serial_ports: Vec::new(),
            serial_error: None,
        });
        assert!(text.contains("not checked"));
        assert!(text.contains("rfcomm bind"));
        assert!(text.contains("--port sim"));
    }

    #[test]
    fn bthenum_instances_give_the_address_of_outgoing_ports() {
        assert_eq!(
            bthenum_address("8&2a6f3c7d&0&001653aabbcc_C00000000"),
            Some(("00:16:53:AA:BB:CC".to_string(), true))
        );
        assert_eq!(
            bthenum_address("8&2a6f3c7d&0&000000000000_00000002"),
            Some((String::new(), false))
        );
        assert_eq!(bthenum_address("ROOT"), None);
        assert_eq!(bthenum_address("8&2a6f3c7d&0&00165_C0"), None);
        assert_eq!(bthenum_address(""), None);
    }

    #[test]
    fn com_ports_mark_bluetooth_and_put_the_outgoing_ones_first() {
        use serialport::{SerialPortInfo, SerialPortType};
        let ports = vec![
            SerialPortInfo {
                port_name: "COM1".into(),
                port_type: SerialPortType::Unknown,
            },
            SerialPortInfo {
                port_name: "COM4".into(),
                port_type: SerialPortType::Unknown,
            },
            SerialPortInfo {
                port_name: "COM12".into(),
                port_type: SerialPortType::Unknown,
            },
            SerialPortInfo {
                port_name: "COM5".into(),
                port_type: SerialPortType::Unknown,
            },
        ];
        let bt = vec![
            (
                "COM4".to_string(),
                "8&1&0&000000000000_00000002".to_string(),
            ),
            (
                "com5".to_string(),
                "8&1&0&001653010203_C00000000".to_string(),
            ),
        ];
        let c = com_ports(ports, &bt);
        let names: Vec<&str> = c.iter().map(|c| c.port.as_str()).collect();
        assert_eq!(names, ["COM5", "COM1", "COM4", "COM12"]);
        assert_eq!(c[0].kind, "bluetooth");
        assert_eq!(c[0].address.as_deref(), Some("00:16:53:01:02:03"));
        assert!(c[2].incoming && c[2].kind == "bluetooth");
        assert_eq!(c[1].kind, "unknown");

        let l = Listing {
            usb: Vec::new(),
            usb_error: None,
            serial: c.iter().map(|c| c.port.clone()).collect(),
            serial_ports: c,
            serial_error: None,
        };
        let text = render(&l);
        assert!(
            text.contains(
                "--port COM5    Bluetooth, outgoing, to 00:16:53:01:02:03 (a LEGO device"
            ),
            "{text}"
        );
        assert!(
            text.contains("--port COM4    Bluetooth, incoming"),
            "{text}"
        );
        assert!(text.contains("--port COM1    serial port"), "{text}");
    }
}
