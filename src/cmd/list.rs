//! `nxt-learn list`: the bricks this machine can see — NXTs on USB (accessible or permission
//! denied) and serial devices that may be a paired NXT (`/dev/rfcomm*`, `/dev/tty.NXT*`).
//! Nothing is sent to any device; a USB brick is only opened to read its serial string.

use std::process::ExitCode;

use crate::link::{bluetooth, usb};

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
}

/// Run `nxt-learn list`.
pub fn run(args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    let (usb, usb_error) = match usb::list() {
        Ok(v) => (v, None),
        Err(e) => (Vec::new(), Some(e.to_string())),
    };
    let listing = Listing {
        usb,
        usb_error,
        serial: bluetooth::candidates()
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&listing)?);
    } else {
        print!("{}", render(&listing));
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
    if l.serial.is_empty() {
        out.push_str(
            "  no candidate devices (pair the brick, then `sudo rfcomm bind 0 <address>` on Linux; on Windows use its COM port: --port COM5)\n",
        );
    }
    for p in &l.serial {
        out.push_str(&format!("  --port bt:{p}\n"));
    }
    out.push_str("Virtual brick (always available):\n  --port sim\n");
    out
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
        });
        assert!(text.contains("not checked"));
        assert!(text.contains("rfcomm bind"));
        assert!(text.contains("--port sim"));
    }
}
