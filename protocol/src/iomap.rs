//! IOMap module IDs, FIND names and sizes, and field offsets (reference Part II §1–§2) for
//! READ IO MAP / WRITE IO MAP. The virtual brick lays out its maps with these; the host's
//! batched observation reads its values at these offsets. Offsets count from the start of
//! the module's IOMap; multi-byte fields are little-endian.

/// One firmware module as FIND FIRST/NEXT MODULE reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModuleInfo {
    /// Module ID.
    pub id: u32,
    /// Name in the FIND reply, e.g. `"Output.mod"`.
    pub name: &'static str,
    /// IOMap size in bytes.
    pub iomap_size: u16,
}

/// Command module ID.
pub const COMMAND: u32 = 0x0001_0001;
/// Output module ID (wire bytes `01 00 02 00`).
pub const OUTPUT: u32 = 0x0002_0001;
/// Input module ID (wire bytes `01 00 03 00`).
pub const INPUT: u32 = 0x0003_0001;
/// Button module ID.
pub const BUTTON: u32 = 0x0004_0001;
/// Comm module ID.
pub const COMM: u32 = 0x0005_0001;
/// IOCtrl module ID.
pub const IOCTRL: u32 = 0x0006_0001;
/// Sound module ID.
pub const SOUND: u32 = 0x0008_0001;
/// Loader module ID.
pub const LOADER: u32 = 0x0009_0001;
/// Display module ID.
pub const DISPLAY: u32 = 0x000A_0001;
/// LowSpeed module ID (wire bytes `01 00 0B 00`).
pub const LOWSPEED: u32 = 0x000B_0001;
/// Ui module ID.
pub const UI: u32 = 0x000C_0001;

/// The modules in scheduler-table order (the order FIND enumerates them): Comm, Input,
/// Button, Display, Loader, LowSpeed, Output, Sound, IOCtrl, Command, Ui.
pub const MODULES: [ModuleInfo; 11] = [
    ModuleInfo {
        id: COMM,
        name: "Comm.mod",
        iomap_size: 1896,
    },
    ModuleInfo {
        id: INPUT,
        name: "Input.mod",
        iomap_size: 416,
    },
    ModuleInfo {
        id: BUTTON,
        name: "Button.mod",
        iomap_size: 36,
    },
    ModuleInfo {
        id: DISPLAY,
        name: "Display.mod",
        iomap_size: 1720,
    },
    ModuleInfo {
        id: LOADER,
        name: "Loader.mod",
        iomap_size: 8,
    },
    ModuleInfo {
        id: LOWSPEED,
        name: "Low Speed.mod",
        iomap_size: 167,
    },
    ModuleInfo {
        id: OUTPUT,
        name: "Output.mod",
        iomap_size: 100,
    },
    ModuleInfo {
        id: SOUND,
        name: "Sound.mod",
        iomap_size: 30,
    },
    ModuleInfo {
        id: IOCTRL,
        name: "IOCtrl.mod",
        iomap_size: 2,
    },
    ModuleInfo {
        id: COMMAND,
        name: "Command.mod",
        iomap_size: 32828,
    },
    ModuleInfo {
        id: UI,
        name: "Ui.mod",
        iomap_size: 40,
    },
];

/// The module with this ID, if the firmware has one.
pub fn module(id: u32) -> Option<&'static ModuleInfo> {
    MODULES.iter().find(|m| m.id == id)
}

/// Output IOMap (100 bytes): three 32-byte `OUTPUT` structs at 0/32/64, then PwnFreq at 96.
pub mod output {
    /// Size of the whole map.
    pub const SIZE: u16 = 100;
    /// Size of one port's struct.
    pub const PORT_SIZE: u16 = 32;
    /// s32 TachoCnt: the count TachoLimit works against.
    pub const TACHO_COUNT: u16 = 0;
    /// s32 BlockTachoCount.
    pub const BLOCK_TACHO_COUNT: u16 = 4;
    /// s32 RotationCount.
    pub const ROTATION_COUNT: u16 = 8;
    /// u32 TachoLimit (RW).
    pub const TACHO_LIMIT: u16 = 12;
    /// s16 MotorRPM (never written by the firmware).
    pub const MOTOR_RPM: u16 = 16;
    /// u8 Flags: update bits, see [`flags`].
    pub const FLAGS: u16 = 18;
    /// u8 Mode: MOTORON 1, BRAKE 2, REGULATED 4.
    pub const MODE: u16 = 19;
    /// s8 Speed: the commanded power.
    pub const SPEED: u16 = 20;
    /// s8 ActualSpeed: the PWM applied (not in GETOUTPUTSTATE).
    pub const ACTUAL_SPEED: u16 = 21;
    /// u8 RegPParameter (default 96).
    pub const REG_P: u16 = 22;
    /// u8 RegIParameter (default 32).
    pub const REG_I: u16 = 23;
    /// u8 RegDParameter (default 32).
    pub const REG_D: u16 = 24;
    /// u8 RunState.
    pub const RUN_STATE: u16 = 25;
    /// u8 RegMode: 0 idle, 1 speed, 2 sync.
    pub const REG_MODE: u16 = 26;
    /// u8 Overloaded.
    pub const OVERLOADED: u16 = 27;
    /// s8 SyncTurnParameter: the turn ratio.
    pub const SYNC_TURN: u16 = 28;
    /// u8 PwnFreq (unused), after the three ports.
    pub const PWN_FREQ: u16 = 96;
    /// Default P, I, D parameters.
    pub const DEFAULT_PID: [u8; 3] = [96, 32, 32];

    /// Start of port `p`'s struct (p = 0 A, 1 B, 2 C).
    pub const fn port_base(p: u8) -> u16 {
        PORT_SIZE * p as u16
    }

    /// Absolute offset of `field` for port `p`, e.g. `field(1, TACHO_COUNT)` = 32.
    pub const fn field(p: u8, field: u16) -> u16 {
        port_base(p) + field
    }

    /// Bits of the Flags byte (processed once per pass).
    pub mod flags {
        /// Apply Mode.
        pub const UPDATE_MODE: u8 = 0x01;
        /// Apply Speed/RunState/TurnRatio.
        pub const UPDATE_SPEED: u8 = 0x02;
        /// Apply TachoLimit (target += limit).
        pub const UPDATE_TACHO_LIMIT: u8 = 0x04;
        /// TachoCount and target := 0 (stops a run-forever motor).
        pub const UPDATE_RESET_COUNT: u8 = 0x08;
        /// Copy RegP/I/D into the driver.
        pub const UPDATE_PID_VALUES: u8 = 0x10;
        /// BlockTachoCount := 0.
        pub const UPDATE_RESET_BLOCK_COUNT: u8 = 0x20;
        /// RotationCount := 0.
        pub const UPDATE_RESET_ROTATION_COUNT: u8 = 0x40;
        /// While set, RunState is not copied back from the driver.
        pub const PENDING_UPDATES: u8 = 0x80;
    }
}

/// Input IOMap (416 bytes): four 20-byte `INPUTSTRUCT`s at 0/20/40/60, then four 84-byte
/// `COLORSTRUCT`s at 80/164/248/332.
pub mod input {
    /// Size of the whole map.
    pub const SIZE: u16 = 416;
    /// Size of one port's struct.
    pub const PORT_SIZE: u16 = 20;
    /// u16 CustomZeroOffset.
    pub const CUSTOM_ZERO_OFFSET: u16 = 0;
    /// u16 ADRaw (raw 0–1023).
    pub const AD_RAW: u16 = 2;
    /// u16 SensorRaw ("normalized").
    pub const SENSOR_RAW: u16 = 4;
    /// s16 SensorValue ("scaled").
    pub const SENSOR_VALUE: u16 = 6;
    /// u8 SensorType.
    pub const SENSOR_TYPE: u16 = 8;
    /// u8 SensorMode.
    pub const SENSOR_MODE: u16 = 9;
    /// u8 SensorBoolean (computed in every mode).
    pub const SENSOR_BOOLEAN: u16 = 10;
    /// u8 DigiPinsDir.
    pub const DIGI_PINS_DIR: u16 = 11;
    /// u8 DigiPinsIn.
    pub const DIGI_PINS_IN: u16 = 12;
    /// u8 DigiPinsOut.
    pub const DIGI_PINS_OUT: u16 = 13;
    /// u8 CustomPctFullScale.
    pub const CUSTOM_PCT_FULL_SCALE: u16 = 14;
    /// u8 CustomActiveStatus.
    pub const CUSTOM_ACTIVE_STATUS: u16 = 15;
    /// u8 InvalidData (bit 0).
    pub const INVALID_DATA: u16 = 16;
    /// Start of the first COLORSTRUCT.
    pub const COLOR_BASE: u16 = 80;
    /// Size of one COLORSTRUCT.
    pub const COLOR_SIZE: u16 = 84;
    /// COLORSTRUCT: u32 Calibration\[3\]\[4\].
    pub const COLOR_CALIBRATION: u16 = 0;
    /// COLORSTRUCT: u16 CalLimits\[2\].
    pub const COLOR_CAL_LIMITS: u16 = 48;
    /// COLORSTRUCT: u16 ADRaw\[4\].
    pub const COLOR_AD_RAW: u16 = 52;
    /// COLORSTRUCT: u16 SensorRaw\[4\].
    pub const COLOR_SENSOR_RAW: u16 = 60;
    /// COLORSTRUCT: s16 SensorValue\[4\].
    pub const COLOR_SENSOR_VALUE: u16 = 68;
    /// COLORSTRUCT: u8 Boolean\[4\] (one byte each, unlike NBC's macro).
    pub const COLOR_BOOLEAN: u16 = 76;
    /// COLORSTRUCT: u8 CalibrationState.
    pub const COLOR_CALIBRATION_STATE: u16 = 80;

    /// Start of port `p`'s struct (p = 0–3).
    pub const fn port_base(p: u8) -> u16 {
        PORT_SIZE * p as u16
    }

    /// Absolute offset of `field` for port `p`.
    pub const fn field(p: u8, field: u16) -> u16 {
        port_base(p) + field
    }

    /// Start of port `p`'s COLORSTRUCT.
    pub const fn color_base(p: u8) -> u16 {
        COLOR_BASE + COLOR_SIZE * p as u16
    }
}

/// LowSpeed IOMap (167 bytes, byte-aligned).
pub mod lowspeed {
    /// Size of the whole map.
    pub const SIZE: u16 = 167;
    /// Size of one buffer struct (Buf\[16\], InPtr, OutPtr, BytesToRx).
    pub const BUF_SIZE: u16 = 19;
    /// Start of the receive buffers.
    pub const IN_BUF: u16 = 0;
    /// Start of the transmit buffers.
    pub const OUT_BUF: u16 = 76;
    /// Within a buffer struct: InPtr.
    pub const IN_PTR: u16 = 16;
    /// Within a buffer struct: OutPtr.
    pub const OUT_PTR: u16 = 17;
    /// Within a buffer struct: BytesToRx.
    pub const BYTES_TO_RX: u16 = 18;
    /// Mode\[p\] at 152 + p: 1 transmitting, 2 receiving, 3 data received.
    pub const MODE: u16 = 152;
    /// ChannelState\[p\] at 156 + p: see [`channel_state`].
    pub const CHANNEL_STATE: u16 = 156;
    /// ErrorType\[p\] at 160 + p: 0 none, 1 not ready, 2 TX error, 3 RX error.
    pub const ERROR_TYPE: u16 = 160;
    /// State: bit p = channel p active.
    pub const STATE: u16 = 164;
    /// Speed (unused).
    pub const SPEED: u16 = 165;
    /// Spare1.
    pub const SPARE1: u16 = 166;

    /// Start of port `p`'s receive buffer struct.
    pub const fn in_buf(p: u8) -> u16 {
        IN_BUF + BUF_SIZE * p as u16
    }

    /// Start of port `p`'s transmit buffer struct.
    pub const fn out_buf(p: u8) -> u16 {
        OUT_BUF + BUF_SIZE * p as u16
    }

    /// ChannelState values.
    pub mod channel_state {
        /// Idle.
        pub const IDLE: u8 = 0;
        /// LSWRITE accepted.
        pub const INIT: u8 = 1;
        /// Loading the buffer.
        pub const LOAD_BUFFER: u8 = 2;
        /// Bit-banging.
        pub const COMMUNICATING: u8 = 3;
        /// Error (sticky until the next LSWRITE).
        pub const ERROR: u8 = 4;
        /// Done, idle next pass.
        pub const DONE: u8 = 5;
    }
}

/// Ui IOMap (40 bytes).
pub mod ui {
    /// Size of the whole map.
    pub const SIZE: u16 = 40;
    /// Pointer pMenu.
    pub const MENU: u16 = 0;
    /// u16 BatteryVoltage in mV (what GETBATTERYLEVEL returns).
    pub const BATTERY_VOLTAGE: u16 = 4;
    /// LMSfilename\[20\].
    pub const LMS_FILENAME: u16 = 6;
    /// u8 Flags.
    pub const FLAGS: u16 = 26;
    /// u8 State.
    pub const STATE: u16 = 27;
    /// u8 Button.
    pub const BUTTON: u16 = 28;
    /// u8 RunState.
    pub const RUN_STATE: u16 = 29;
    /// u8 BatteryState 0–4.
    pub const BATTERY_STATE: u16 = 30;
    /// u8 BluetoothState.
    pub const BLUETOOTH_STATE: u16 = 31;
    /// u8 UsbState.
    pub const USB_STATE: u16 = 32;
    /// u8 SleepTimeout in minutes.
    pub const SLEEP_TIMEOUT: u16 = 33;
    /// u8 SleepTimer: minutes elapsed.
    pub const SLEEP_TIMER: u16 = 34;
    /// u8 Rechargeable: 1 with the LEGO pack.
    pub const RECHARGEABLE: u16 = 35;
    /// u8 Volume.
    pub const VOLUME: u16 = 36;
    /// u8 Error.
    pub const ERROR: u16 = 37;
    /// u8 OBPPointer.
    pub const OBP_POINTER: u16 = 38;
    /// u8 ForceOff.
    pub const FORCE_OFF: u16 = 39;
}

/// Button IOMap (36 bytes): four 8-byte counter blocks, then State\[4\] at 32.
/// Index 0 = exit, 1 = right, 2 = left, 3 = enter.
pub mod button {
    /// Size of the whole map.
    pub const SIZE: u16 = 36;
    /// Size of one button's counter block.
    pub const COUNTER_SIZE: u16 = 8;
    /// Within a counter block: PressedCnt.
    pub const PRESSED_COUNT: u16 = 0;
    /// Within a counter block: LongPressCnt.
    pub const LONG_PRESS_COUNT: u16 = 1;
    /// Within a counter block: ShortRelCnt.
    pub const SHORT_RELEASE_COUNT: u16 = 2;
    /// Within a counter block: LongRelCnt.
    pub const LONG_RELEASE_COUNT: u16 = 3;
    /// Within a counter block: RelCnt.
    pub const RELEASE_COUNT: u16 = 4;
    /// State\[b\] at 32 + b; bit 0x80 = pressed now.
    pub const STATE: u16 = 32;
    /// The "pressed now" bit of a State byte.
    pub const PRESSED_NOW: u8 = 0x80;
}

/// Sound IOMap (30 bytes).
pub mod sound {
    /// Size of the whole map.
    pub const SIZE: u16 = 30;
    /// u16 Freq.
    pub const FREQ: u16 = 0;
    /// u16 Duration.
    pub const DURATION: u16 = 2;
    /// u16 SampleRate.
    pub const SAMPLE_RATE: u16 = 4;
    /// SoundFilename\[20\].
    pub const FILENAME: u16 = 6;
    /// u8 Flags (1 update, 2 running).
    pub const FLAGS: u16 = 26;
    /// u8 State (0 idle, 2 file, 3 tone, 4 stop).
    pub const STATE: u16 = 27;
    /// u8 Mode (0 once, 1 loop, 2 tone).
    pub const MODE: u16 = 28;
    /// u8 Volume 0–4.
    pub const VOLUME: u16 = 29;
}

/// Command IOMap (32828 bytes): only the fields a host or simulator reads.
pub mod command {
    /// Size of the whole map.
    pub const SIZE: u16 = 32828;
    /// FormatString\[16\].
    pub const FORMAT_STRING: u16 = 0;
    /// u32 Tick: milliseconds since power-on.
    pub const TICK: u16 = 20;
    /// u8 ProgStatus.
    pub const PROG_STATUS: u16 = 28;
    /// u8 Awake.
    pub const AWAKE: u16 = 29;
    /// FileName\[20\] of the running program.
    pub const FILE_NAME: u16 = 32;
    /// MemoryPool\[32768\].
    pub const MEMORY_POOL: u16 = 52;
    /// u32 SyncTime.
    pub const SYNC_TIME: u16 = 32820;
    /// u32 SyncTick.
    pub const SYNC_TICK: u16 = 32824;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_match_reference_absolute_values() {
        assert_eq!(output::field(1, output::TACHO_COUNT), 32);
        assert_eq!(output::field(1, output::TACHO_LIMIT), 44);
        assert_eq!(output::field(1, output::FLAGS), 50);
        assert_eq!(output::field(1, output::ACTUAL_SPEED), 53);
        assert_eq!(output::field(1, output::RUN_STATE), 57);
        assert_eq!(output::field(2, output::RUN_STATE), 89);
        assert_eq!(output::field(2, output::FLAGS), 82);
        assert_eq!(input::field(1, input::SENSOR_BOOLEAN), 30);
        assert_eq!(input::field(2, input::INVALID_DATA), 56);
        assert_eq!(input::color_base(3), 332);
        assert_eq!(input::color_base(3) + input::COLOR_SIZE, input::SIZE);
        assert_eq!(lowspeed::out_buf(3) + lowspeed::BUF_SIZE, lowspeed::MODE);
        assert_eq!(module(LOWSPEED).map(|m| m.name), Some("Low Speed.mod"));
        assert_eq!(OUTPUT.to_le_bytes(), [0x01, 0x00, 0x02, 0x00]);
        for m in MODULES {
            let size = match m.id {
                OUTPUT => output::SIZE,
                INPUT => input::SIZE,
                LOWSPEED => lowspeed::SIZE,
                UI => ui::SIZE,
                BUTTON => button::SIZE,
                SOUND => sound::SIZE,
                COMMAND => command::SIZE,
                _ => continue,
            };
            assert_eq!(m.iomap_size, size, "{}", m.name);
        }
    }
}
