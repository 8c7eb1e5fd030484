//! The Comm module's command interpreter (FW `c_comm.c` `cCommInterprete`, `c_cmd.c`
//! `cCmdHandleRemoteCommands`): one telegram in, at most one reply out, built from the state
//! the previous pass left. Telegrams are parsed here from raw bytes, as the firmware does, so
//! any byte sequence gets the firmware's answer (short telegrams read zeros where the firmware
//! would read stale buffer bytes). Key function: [`Firmware::interpret`].

use super::iomap::{self, COMMAND, INPUT, LOWSPEED as LOWSPEED_MOD, MODULES, OUTPUT, UI};
use super::lowspeed::LsWrite;
use super::output::{UPDATE_MODE, UPDATE_RESET_BLOCK_COUNT, UPDATE_RESET_COUNT};
use super::output::{UPDATE_RESET_ROTATION_COUNT, UPDATE_SPEED, UPDATE_TACHO_LIMIT};
use super::{Firmware, Interface};
use nxt_protocol::opcode as opc;
use nxt_protocol::Status;

/// Protocol version 1.124 and firmware 1.31, as GETFIRMWAREVERSION reports them.
const FIRMWARE_VERSION: [u8; 4] = [0x7C, 0x01, 0x1F, 0x01];

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

/// A zero-padded copy of a telegram the size of the interface's receive buffer.
struct Packet {
    b: [u8; 128],
}

impl Firmware {
    /// Interpret one telegram (type byte first, no length prefix). Returns the reply for
    /// reply-required telegrams; `None` for `0x80`/`0x81`, unknown type bytes, telegrams too
    /// short to carry an opcode, and telegrams longer than the interface's receive buffer.
    pub fn interpret(&mut self, iface: Interface, telegram: &[u8]) -> Option<Vec<u8>> {
        if telegram.len() < 2 || telegram.len() > iface.buffer_len() {
            return None;
        }
        let ty = telegram[0];
        if !matches!(
            ty,
            opc::DIRECT | opc::SYSTEM | opc::DIRECT_NO_REPLY | opc::SYSTEM_NO_REPLY
        ) {
            // 0x02 only feeds a running program's mailbox, and no program runs.
            return None;
        }
        let mut p = Packet { b: [0; 128] };
        p.b[..telegram.len()].copy_from_slice(telegram);
        let op = telegram[1];
        let (status, payload) = if ty & opc::SYSTEM == 0 {
            self.direct(op, &p)
        } else {
            self.system(op, &p, telegram.len(), iface)
        };
        if ty & opc::NO_REPLY_FLAG != 0 {
            return None;
        }
        let mut reply = Vec::with_capacity(3 + payload.len());
        reply.extend_from_slice(&[opc::REPLY, op, status]);
        reply.extend_from_slice(&payload);
        Some(reply)
    }

    fn direct(&mut self, op: u8, p: &Packet) -> (u8, Vec<u8>) {
        let b = &p.b;
        match op {
            opc::START_PROGRAM | opc::PLAY_SOUND_FILE => (Status::OUT_OF_RANGE.0, vec![]), // no such file
            opc::STOP_PROGRAM => (Status::NO_PROGRAM.0, vec![]),
            opc::PLAY_TONE => {
                let (freq, ms) = (u16_at(b, 2), u16_at(b, 4));
                tracing::info!(
                    freq_hz = freq.clamp(220, 14080),
                    duration_ms = ms,
                    "play tone"
                );
                (Status::SUCCESS.0, vec![])
            }
            opc::SET_OUTPUT_STATE => self.set_output_state(b),
            opc::SET_INPUT_MODE => {
                let port = usize::from(b[2]);
                if port >= 4 {
                    return (Status::OUT_OF_RANGE.0, vec![]);
                }
                self.input.set_mode(port, b[3], b[4]);
                (Status::SUCCESS.0, vec![])
            }
            opc::GET_OUTPUT_STATE => self.get_output_state(b[2]),
            opc::GET_INPUT_VALUES => self.get_input_values(b[2]),
            opc::RESET_INPUT_SCALED_VALUE => {
                let port = usize::from(b[2]);
                if port >= 4 {
                    return (Status::OUT_OF_RANGE.0, vec![]);
                }
                self.input.reset_scaled(port);
                (Status::SUCCESS.0, vec![])
            }
            opc::MESSAGE_WRITE => (Status::NO_PROGRAM.0, vec![]),
            opc::RESET_MOTOR_POSITION => {
                let Some(m) = self.output.motors.get_mut(usize::from(b[2])) else {
                    return (Status::OUT_OF_RANGE.0, vec![]);
                };
                m.flags |= if b[3] != 0 {
                    UPDATE_RESET_BLOCK_COUNT
                } else {
                    UPDATE_RESET_ROTATION_COUNT
                };
                (Status::SUCCESS.0, vec![])
            }
            opc::GET_BATTERY_LEVEL => {
                (Status::SUCCESS.0, self.ui.battery_mv.to_le_bytes().to_vec())
            }
            opc::STOP_SOUND_PLAYBACK => {
                tracing::info!("stop sound playback");
                (Status::SUCCESS.0, vec![])
            }
            opc::KEEP_ALIVE => {
                self.ui.reset_sleep_timer();
                (
                    Status::SUCCESS.0,
                    self.ui.sleep_timeout_ms().to_le_bytes().to_vec(),
                )
            }
            opc::LS_GET_STATUS => self.ls_get_status(b[2]),
            opc::LS_WRITE => self.ls_write(b),
            opc::LS_READ => self.ls_read(b[2]),
            opc::GET_CURRENT_PROGRAM_NAME => (Status::NO_PROGRAM.0, vec![0; 20]),
            opc::MESSAGE_READ => (Status::NO_PROGRAM.0, vec![0; 61]),
            opc::UPDATE_RESET_COUNT => {
                let Some(m) = self.output.motors.get_mut(usize::from(b[2])) else {
                    return (Status::OUT_OF_RANGE.0, vec![]);
                };
                m.flags |= UPDATE_RESET_COUNT;
                (Status::SUCCESS.0, vec![])
            }
            _ => (Status::UNKNOWN_COMMAND.0, vec![]),
        }
    }

    /// SETOUTPUTSTATE: store the fields, raise MODE|SPEED|TACHO_LIMIT; no counter is touched.
    fn set_output_state(&mut self, b: &[u8]) -> (u8, Vec<u8>) {
        let ports: &[usize] = match b[2] {
            0 => &[0],
            1 => &[1],
            2 => &[2],
            0xFF => &[0, 1, 2],
            _ => return (Status::OUT_OF_RANGE.0, vec![]),
        };
        for &i in ports {
            let m = &mut self.output.motors[i];
            m.speed = b[3] as i8;
            m.mode = b[4];
            m.reg_mode = b[5];
            m.sync_turn = b[6] as i8;
            m.run_state = b[7];
            m.tacho_limit = u32_at(b, 8);
            m.flags |= UPDATE_MODE | UPDATE_SPEED | UPDATE_TACHO_LIMIT;
        }
        (Status::SUCCESS.0, vec![])
    }

    fn get_output_state(&self, port: u8) -> (u8, Vec<u8>) {
        let Some(m) = self.output.motors.get(usize::from(port)) else {
            return (Status::OUT_OF_RANGE.0, vec![0; 22]);
        };
        let mut v = vec![
            port,
            m.speed as u8,
            m.mode,
            m.reg_mode,
            m.sync_turn as u8,
            m.run_state,
        ];
        v.extend_from_slice(&m.tacho_limit.to_le_bytes());
        v.extend_from_slice(&m.tacho_count.to_le_bytes());
        v.extend_from_slice(&m.block_count.to_le_bytes());
        v.extend_from_slice(&m.rotation_count.to_le_bytes());
        (Status::SUCCESS.0, v)
    }

    fn get_input_values(&self, port: u8) -> (u8, Vec<u8>) {
        let Some(p) = self.input.ports.get(usize::from(port)) else {
            return (Status::OUT_OF_RANGE.0, vec![0; 13]);
        };
        let valid = u8::from(p.invalid_data & 1 == 0);
        let mut v = vec![port, valid, 0, p.sensor_type, p.sensor_mode];
        v.extend_from_slice(&p.ad_raw.to_le_bytes());
        v.extend_from_slice(&p.sensor_raw.to_le_bytes());
        v.extend_from_slice(&p.sensor_value.to_le_bytes());
        // The firmware copies the normalized value into the "calibrated" field.
        v.extend_from_slice(&p.sensor_raw.to_le_bytes());
        (Status::SUCCESS.0, v)
    }

    fn ls_get_status(&self, port: u8) -> (u8, Vec<u8>) {
        let port = usize::from(port);
        if port >= 4 {
            return (Status::OUT_OF_RANGE.0, vec![]);
        }
        let status = self.lowspeed.status(port, &self.input);
        (status, vec![self.lowspeed.bytes_ready(port)])
    }

    fn ls_write(&mut self, b: &[u8]) -> (u8, Vec<u8>) {
        let port = usize::from(b[2]);
        if port >= 4 {
            return (Status::OUT_OF_RANGE.0, vec![]);
        }
        let (tx_len, rx) = (usize::from(b[3]), b[4]);
        let tx = &b[5..(5 + tx_len).min(b.len())];
        let w = LsWrite { port, tx, rx };
        (self.lowspeed.write(&w, &self.input), vec![])
    }

    /// LSREAD: on success the count and 16 zero-padded bytes; on an error status no data, and
    /// only 16 − count padding bytes (the firmware's short reply).
    fn ls_read(&mut self, port: u8) -> (u8, Vec<u8>) {
        let port = usize::from(port);
        if port >= 4 {
            return (Status::OUT_OF_RANGE.0, vec![]);
        }
        let (status, count, data) = self.lowspeed.read(port, &self.input);
        let mut v = vec![count];
        if status == Status::SUCCESS.0 {
            v.extend_from_slice(&data);
            v.resize(17, 0);
        } else {
            v.resize(17 - usize::from(count.min(16)), 0);
        }
        (status, v)
    }

    fn system(&mut self, op: u8, p: &Packet, len: usize, iface: Interface) -> (u8, Vec<u8>) {
        let b = &p.b;
        match op {
            opc::GET_FIRMWARE_VERSION => (Status::SUCCESS.0, FIRMWARE_VERSION.to_vec()),
            opc::GET_DEVICE_INFO => {
                let mut v = vec![0u8; 15];
                let n = self.name.len().min(14);
                v[..n].copy_from_slice(&self.name[..n]);
                v.extend_from_slice(&self.bt_address);
                v.push(0);
                v.extend_from_slice(&[0; 4]); // link quality
                v.extend_from_slice(&self.loader.free_user_flash().to_le_bytes());
                (Status::SUCCESS.0, v)
            }
            opc::loader::BT_GET_ADDRESS => {
                // BTGETADR: the 7 address bytes GETDEVICEINFO carries.
                let mut v = self.bt_address.to_vec();
                v.push(0);
                (Status::SUCCESS.0, v)
            }
            opc::loader::SET_BRICK_NAME => {
                let raw = &b[2..17];
                let end = raw.iter().position(|&c| c == 0).unwrap_or(raw.len());
                self.name = raw[..end].to_vec();
                (Status::SUCCESS.0, vec![])
            }
            opc::FIND_FIRST_MODULE => self.find_first(b),
            opc::FIND_NEXT_MODULE => self.find_next(),
            opc::CLOSE_MODULE_HANDLE => {
                self.search = None;
                (Status::SUCCESS.0, vec![0])
            }
            opc::READ_IO_MAP => self.read_iomap(b, iface),
            opc::WRITE_IO_MAP => self.write_iomap(b),
            op => self
                .loader
                .answer(op, b, len, iface)
                .unwrap_or((Status::UNKNOWN_COMMAND.0, vec![])),
        }
    }

    fn find_first(&mut self, b: &[u8]) -> (u8, Vec<u8>) {
        if self.search.is_some() {
            return (Status::NO_MORE_HANDLES.0, vec![0; 31]);
        }
        let raw = &b[2..22];
        let end = raw.iter().position(|&c| c == 0).unwrap_or(raw.len());
        self.search = Some((String::from_utf8_lossy(&raw[..end]).into_owned(), 0));
        self.find_next()
    }

    fn find_next(&mut self) -> (u8, Vec<u8>) {
        let Some((pattern, from)) = self.search.clone() else {
            return (Status::ILLEGAL_HANDLE.0, vec![0; 31]);
        };
        let hit = MODULES
            .iter()
            .enumerate()
            .skip(from)
            .find(|(_, m)| iomap::matches(&pattern, m.name));
        let Some((i, m)) = hit else {
            self.search = None;
            return (Status::MODULE_NOT_FOUND.0, vec![0; 31]);
        };
        self.search = Some((pattern, i + 1));
        let mut v = vec![0u8]; // handle: always 0
        let mut name = [0u8; 20];
        name[..m.name.len()].copy_from_slice(m.name.as_bytes());
        v.extend_from_slice(&name);
        v.extend_from_slice(&m.id.to_le_bytes());
        v.extend_from_slice(&0u32.to_le_bytes()); // module size: always 0
        v.extend_from_slice(&m.iomap_size.to_le_bytes());
        (Status::SUCCESS.0, v)
    }

    /// The bytes of a module's IO map, for the modules this emulation keeps.
    fn iomap_bytes(&self, id: u32, size: usize) -> Vec<u8> {
        match id {
            OUTPUT => self.output.to_bytes().to_vec(),
            INPUT => self.input.to_bytes().to_vec(),
            LOWSPEED_MOD => self.lowspeed.to_bytes().to_vec(),
            UI => self.ui.to_bytes().to_vec(),
            COMMAND => {
                let mut v = vec![0u8; size];
                let tick = (self.pass as u32).to_le_bytes();
                v[20..24].copy_from_slice(&tick);
                v
            }
            _ => vec![0u8; size],
        }
    }

    /// READ IO MAP: the count is clamped by the interface the telegram came in on.
    fn read_iomap(&self, b: &[u8], iface: Interface) -> (u8, Vec<u8>) {
        let id = u32_at(b, 2);
        let offset = usize::from(u16_at(b, 6));
        let n = usize::from(u16_at(b, 8)).min(iface.max_iomap_read());
        let mut v = id.to_le_bytes().to_vec();
        let status = match iomap::module(id) {
            None => Status::MODULE_NOT_FOUND.0,
            Some(m) if offset + n > usize::from(m.iomap_size) => Status::OUT_OF_BOUNDARY.0,
            Some(m) => {
                let bytes = self.iomap_bytes(id, usize::from(m.iomap_size));
                v.extend_from_slice(&(n as u16).to_le_bytes());
                v.extend_from_slice(&bytes[offset..offset + n]);
                return (Status::SUCCESS.0, v);
            }
        };
        v.extend_from_slice(&0u16.to_le_bytes());
        v.resize(6 + n, 0);
        (status, v)
    }

    /// WRITE IO MAP: no clamp and no check against the telegram length; bytes past the end
    /// of the received telegram are what the buffer holds (zeros here).
    fn write_iomap(&mut self, b: &[u8; 128]) -> (u8, Vec<u8>) {
        let id = u32_at(b, 2);
        let offset = usize::from(u16_at(b, 6));
        let n = usize::from(u16_at(b, 8));
        let mut v = id.to_le_bytes().to_vec();
        let status = match iomap::module(id) {
            None => Status::MODULE_NOT_FOUND.0,
            Some(m) if offset + n > usize::from(m.iomap_size) => Status::OUT_OF_BOUNDARY.0,
            Some(m) => {
                let mut bytes = self.iomap_bytes(id, usize::from(m.iomap_size));
                for (i, byte) in bytes[offset..offset + n].iter_mut().enumerate() {
                    *byte = b.get(10 + i).copied().unwrap_or(0);
                }
                self.apply_iomap(id, &bytes);
                v.extend_from_slice(&(n as u16).to_le_bytes());
                return (Status::SUCCESS.0, v);
            }
        };
        v.extend_from_slice(&0u16.to_le_bytes());
        (status, v)
    }

    fn apply_iomap(&mut self, id: u32, bytes: &[u8]) {
        match id {
            OUTPUT => {
                if let Ok(a) = bytes.try_into() {
                    self.output.apply_bytes(a);
                }
            }
            INPUT => {
                if let Ok(a) = bytes.try_into() {
                    self.input.apply_bytes(a);
                }
            }
            LOWSPEED_MOD => {
                if let Ok(a) = bytes.try_into() {
                    self.lowspeed.apply_bytes(a);
                }
            }
            UI => {
                if let Ok(a) = bytes.try_into() {
                    self.ui.apply_bytes(a);
                }
            }
            _ => {}
        }
    }
}
