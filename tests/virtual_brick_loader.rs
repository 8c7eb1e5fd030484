#![allow(clippy::unwrap_used)]
//! The virtual brick's flash file system commands, driven through bytes only: every answer has
//! the firmware's full reply size and loader status code (FW `c_comm.c` `cCommInterpreteCmd`,
//! `c_loader.c`, `d_loader.c`). The brick's flash is empty, so nothing can be found, opened,
//! read or deleted, and no handle is ever open.

use nxt_learn::sim::firmware::Interface;
use nxt_protocol::{decode_reply, Reply, Request, Status};

use crate::common::TelegramRig as Rig;

/// Loader codes nxt-protocol has no name for.
const HANDLE_ALREADY_CLOSED: u8 = 0x88;
const UNDEFINED_ERROR: u8 = 0x8A;

impl Rig {
    fn device_info(&mut self) -> (String, [u8; 6], u32) {
        let req = Request::GetDeviceInfo;
        let mut buf = Vec::new();
        let sent = req.encode(true, &mut buf).unwrap();
        assert!(sent.expects_reply);
        let r = self.ask_both(&buf);
        match decode_reply(&req, &r).unwrap() {
            Reply::DeviceInfo {
                name,
                bt_address,
                free_flash,
                ..
            } => (name.to_string(), bt_address, free_flash),
            other => panic!("GETDEVICEINFO decoded as {other:?}"),
        }
    }
}

/// `01 op name[20]` (NUL-padded) plus trailing bytes.
fn named(op: u8, name: &[u8], tail: &[u8]) -> Vec<u8> {
    let mut t = vec![0x01, op];
    let mut f = [0u8; 20];
    f[..name.len()].copy_from_slice(name);
    t.extend_from_slice(&f);
    t.extend_from_slice(tail);
    t
}

fn padded(head: &[u8], len: usize) -> Vec<u8> {
    let mut v = head.to_vec();
    v.resize(len, 0);
    v
}

#[test]
fn find_first_on_an_empty_flash_is_file_not_found_with_a_28_byte_reply() {
    let mut r = Rig::new();
    // nxt-python's find_files("*.*") telegram, as the issue saw it answered with 0xBE.
    let got = r.ask_both(&named(0x86, b"*.*", &[]));
    let want = padded(&[0x02, 0x86, Status::FILE_NOT_FOUND.0, 0x00], 28);
    assert_eq!(got, want);
    // Other pattern kinds search the same empty table.
    for p in [&b"*.rxe"[..], b"prog.*", b"exact.txt"] {
        assert_eq!(r.ask_both(&named(0x86, p, &[])), want, "pattern {p:?}");
    }
    // The failed search took no handle, so none is left to go on with.
    let next = r.ask_both(&[0x01, 0x87, 0x00]);
    assert_eq!(
        next,
        padded(&[0x02, 0x87, Status::FILE_NOT_FOUND.0, 0x00], 28)
    );
}

#[test]
fn a_name_longer_than_19_characters_is_illegal() {
    let mut r = Rig::new();
    let long = b"abcdefghijklmnop.txt"; // 20 bytes: no NUL in the field
    let got = r.ask_both(&named(0x86, long, &[]));
    assert_eq!(
        got,
        padded(&[0x02, 0x86, Status::ILLEGAL_FILE_NAME.0, 0x00], 28)
    );
    let got = r.ask_both(&named(0x80, long, &[]));
    assert_eq!(
        got,
        vec![0x02, 0x80, Status::ILLEGAL_FILE_NAME.0, 0, 0, 0, 0, 0]
    );
    // 19 characters are fine: simply not there.
    let got = r.ask_both(&named(0x80, b"abcdefghijklmno.txt", &[]));
    assert_eq!(got[2], Status::FILE_NOT_FOUND.0);
}

#[test]
fn open_read_and_delete_of_a_missing_file_are_file_not_found() {
    let mut r = Rig::new();
    let got = r.ask_both(&named(0x80, b"thesis.rxe", &[]));
    assert_eq!(
        got,
        vec![0x02, 0x80, Status::FILE_NOT_FOUND.0, 0x00, 0, 0, 0, 0]
    );
    // DELETE echoes the name it was given as 20 bytes.
    let got = r.ask_both(&named(0x85, b"thesis.rxe", &[]));
    let mut want = vec![0x02, 0x85, Status::FILE_NOT_FOUND.0];
    want.extend_from_slice(&padded(b"thesis.rxe", 20));
    assert_eq!(got, want);
    let got = r.ask_both(&named(0x8C, b"log.dat", &[]));
    assert_eq!(
        got,
        vec![0x02, 0x8C, Status::FILE_NOT_FOUND.0, 0x00, 0, 0, 0, 0]
    );
}

#[test]
fn handles_that_are_not_open_get_the_firmware_codes() {
    let mut r = Rig::new();
    for h in [0u8, 7, 15] {
        assert_eq!(
            r.ask_both(&[0x01, 0x84, h]),
            vec![0x02, 0x84, HANDLE_ALREADY_CLOSED, h]
        );
        // READ keeps its full size (status, handle, the requested count, the data).
        assert_eq!(
            r.ask_both(&[0x01, 0x82, h, 5, 0]),
            padded(&[0x02, 0x82, Status::ILLEGAL_HANDLE.0, h, 5, 0], 11)
        );
        assert_eq!(
            r.ask_both(&[0x01, 0x83, h, 1, 2, 3]),
            vec![0x02, 0x83, Status::ILLEGAL_HANDLE.0, h, 0, 0]
        );
    }
    // Past the 16-entry table the firmware's CLOSE does not look: success.
    assert_eq!(
        r.ask_both(&[0x01, 0x84, 0xFF]),
        vec![0x02, 0x84, Status::SUCCESS.0, 0xFF]
    );
    assert_eq!(r.ask_both(&[0x01, 0x87, 0x40])[2], Status::ILLEGAL_HANDLE.0);
}

#[test]
fn a_usb_read_answer_fits_the_64_byte_endpoint() {
    let mut r = Rig::new();
    let usb = r.ask_on(Interface::Usb, &[0x01, 0x82, 0, 200, 0]).unwrap();
    assert_eq!(usb.len(), 64);
    assert_eq!(&usb[2..6], &[Status::ILLEGAL_HANDLE.0, 0, 200, 0]);
    let bt = r
        .ask_on(Interface::Bluetooth, &[0x01, 0x82, 0, 100, 0])
        .unwrap();
    assert_eq!(bt.len(), 106);
}

#[test]
fn poll_length_and_poll_show_empty_buffers() {
    let mut r = Rig::new();
    assert_eq!(r.ask_both(&[0x01, 0xA1, 0x00]), vec![0x02, 0xA1, 0, 0, 0]);
    assert_eq!(r.ask_both(&[0x01, 0xA1, 0x01]), vec![0x02, 0xA1, 0, 1, 0]);
    assert_eq!(
        r.ask_both(&[0x01, 0xA2, 0x00, 10]),
        padded(&[0x02, 0xA2, 0, 0, 0], 15)
    );
    // More than a USB reply can carry: 57 is the most, 58 is refused.
    let ok = r.ask_on(Interface::Usb, &[0x01, 0xA2, 0x00, 57]).unwrap();
    assert_eq!(ok.len(), 62);
    let refused = r.ask_on(Interface::Usb, &[0x01, 0xA2, 0x00, 58]).unwrap();
    assert_eq!(refused, vec![0x02, 0xA2, UNDEFINED_ERROR, 0, 0]);
    let bt = r
        .ask_on(Interface::Bluetooth, &[0x01, 0xA2, 0x01, 121])
        .unwrap();
    assert_eq!((bt.len(), bt[2]), (126, 0));
}

#[test]
fn bt_address_and_free_flash_agree_with_device_info() {
    let mut r = Rig::new();
    let (name, addr, free) = r.device_info();
    assert_eq!(name, "NXT");
    let got = r.ask_both(&[0x01, 0x9A]);
    let mut want = vec![0x02, 0x9A, 0x00];
    want.extend_from_slice(&addr);
    want.push(0);
    assert_eq!(got, want);
    assert!(free > 0 && free < 256 * 1024, "free flash {free}");
    // Deleting everything leaves the empty flash as it was.
    assert_eq!(r.ask_both(&[0x01, 0xA0]), vec![0x02, 0xA0, 0x00]);
    r.ask_both(&named(0x85, b"x.txt", &[]));
    assert_eq!(r.device_info().2, free);
}

#[test]
fn no_reply_loader_telegrams_get_no_reply() {
    let mut r = Rig::new();
    for t in [
        named(0x86, b"*.*", &[]),
        named(0x85, b"x.txt", &[]),
        vec![0x01, 0x84, 0x00],
        vec![0x01, 0xA1, 0x00],
    ] {
        let mut quiet = t.clone();
        quiet[0] = 0x81;
        assert_eq!(r.ask_on(Interface::Usb, &quiet), None, "{quiet:02X?}");
    }
    // And the stream stays in step.
    assert_eq!(r.ask_both(&[0x01, 0x88])[2], Status::SUCCESS.0);
}
