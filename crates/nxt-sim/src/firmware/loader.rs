//! The Loader module's flash file system (FW `c_loader.c` `cLoaderFileRq`, `d_loader.c`), as
//! the system commands of `c_comm.c` `cCommInterpreteCmd` see it: OPEN READ/WRITE (plain,
//! linear, data, append), READ, WRITE, CLOSE, DELETE, FIND FIRST/NEXT, DELETE USER FLASH, plus
//! the Comm-side POLL LENGTH/POLL (no program runs, so the poll buffers stay empty). Each
//! answer has the firmware's full reply size and loader status codes. [`super::comm`] routes
//! the telegrams here; BTGETADR and GETDEVICEINFO stay there.
//!
//! Wiring: the brick's Comm module owns one `Loader` (its `loader` field) and passes every
//! system command it does not answer itself here, so files written over the link stay on the
//! virtual flash for the life of the brick and free flash goes down as they are written.
//!
//! Semantics kept from the firmware: 16 handles shared by reads, searches and downloads (a
//! temporary one is taken by every lookup, so its number shows up in error replies); names of
//! at most 19 characters, compared case-insensitively; the four pattern kinds of
//! `dLoaderInsertSearchStr` (`*.*`, `name.*`, `*.ext`, full name); new files first in the file
//! table; a system file exists only once it was written to its declared size and closed
//! (closing it early discards it and still answers success); data files exist from OPEN
//! WRITE DATA on and keep what was written; at most 4 downloads at a time (write buffers);
//! CLOSE of a handle past the table answers success, as the firmware does not check it; a
//! READ answer carries the *requested* count and pads with zeros past the end of file; on USB
//! a READ answers at most 58 data bytes. Free flash counts 256-byte sectors with the
//! firmware's per-file header (36 bytes plus 2 per further sector); GETDEVICEINFO reports the
//! value the Loader IO map holds, refreshed when a file is created or deleted.
//!
//! Left out: flash fragmentation (linear files never fail with 0x89), the Bluetooth extended
//! (multi-packet) transfer modes (a long Bluetooth READ is cut to one telegram, a
//! WRITE must fit one telegram), OPEN READ LINEAR (the firmware builds no reply for it), the
//! file version sector and the handle leak of OPEN READ on an empty file. Key type:
//! [`Loader`].

use super::Interface;

use nxt_protocol::opcode::loader as op;
use nxt_protocol::Status;

/// Handles in the firmware's handle table (`MAX_HANDLES`).
pub const MAX_HANDLES: usize = 16;
/// Files the file table holds (`FILETABLE_SIZE - 1`).
pub const MAX_FILES: usize = 127;
/// Downloads at a time (`MAX_WRITE_BUFFERS`).
pub const MAX_WRITE_BUFFERS: usize = 4;
/// Longest file name (`FILENAME_LENGTH`).
pub const MAX_NAME_LEN: usize = 19;
/// Flash sector size in bytes.
pub const SECTOR_SIZE: u32 = 256;
/// Free user-flash sectors of the emulated brick with no files: 88 KiB, about what a brick
/// running firmware 1.31 reports once its files are deleted.
pub const USER_SECTORS: u32 = 352;
/// The fixed part of a file header: name, start address, file size, data size, checksum, type.
const HEADER_FIXED: u32 = 36;

/// Whether a file's contents are complete at creation (system) or grow (data).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    System,
    Data,
}

/// One file in the table.
#[derive(Debug, Clone)]
struct File {
    /// As the client spelled it (matching ignores case).
    name: Vec<u8>,
    /// Declared size (FileSize): FIND reports it.
    size: u32,
    /// Bytes readable (DataSize): OPEN READ reports it; a data file's grows on CLOSE.
    data_size: u32,
    data: Vec<u8>,
    kind: Kind,
    /// Flash sectors the file takes, header included.
    sectors: u32,
}

/// How a search pattern matches (FW `dLoaderInsertSearchStr`).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Pattern {
    /// `*.*` anywhere in the pattern: everything.
    All,
    /// `name.*`: names starting with these (upper-case) bytes.
    Prefix(Vec<u8>),
    /// `*.ext`: names containing these 4 upper-case bytes.
    Contains(Vec<u8>),
    /// A full name, upper-case.
    Full(Vec<u8>),
}

impl Pattern {
    fn parse(p: &[u8]) -> Self {
        if contains(p, b"*.*") {
            Pattern::All
        } else if contains(p, b".*") {
            Pattern::Prefix(upper(&p[..p.len().saturating_sub(1)]))
        } else if contains(p, b"*.") {
            Pattern::Contains(
                upper(p.get(1..).unwrap_or_default())
                    .into_iter()
                    .take(4)
                    .collect(),
            )
        } else {
            Pattern::Full(upper(p))
        }
    }

    fn matches(&self, name: &[u8]) -> bool {
        let name = upper(name);
        match self {
            Pattern::All => true,
            Pattern::Prefix(p) => name.starts_with(p),
            Pattern::Contains(p) => contains(&name, p),
            Pattern::Full(p) => name == *p,
        }
    }
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    needle.is_empty() || hay.windows(needle.len()).any(|w| w == needle)
}

fn upper(b: &[u8]) -> Vec<u8> {
    b.to_ascii_uppercase()
}

/// A file being written through a handle.
#[derive(Debug, Clone)]
struct Download {
    kind: Kind,
    /// Bytes still allowed (DataLength).
    remaining: u32,
    /// A WRITE went past the end: the file is discarded on CLOSE, WRITE answers 0x84.
    overflow: bool,
    /// A system file's name, size, bytes and sectors until CLOSE puts it into the table
    /// (a data file is in the table from the start).
    pending: Option<File>,
}

/// What a handle is doing.
#[derive(Debug, Clone, Default)]
enum Use {
    #[default]
    Free,
    /// Open for reading at a byte position.
    Reading { pos: u32 },
    /// An open FIND FIRST search.
    Searching,
    /// Open for writing.
    Writing(Download),
    /// Taken for the duration of one command (a lookup before an open or a delete).
    Lookup,
}

/// One entry of the handle table.
#[derive(Debug, Clone, Default)]
struct Handle {
    what: Use,
    /// Table index of the file this handle is on (`None` before the first match).
    file: Option<usize>,
    /// The pattern or name this handle looked up.
    pattern: Option<Pattern>,
}

/// The flash file system and its handle table.
#[derive(Debug, Clone)]
pub struct Loader {
    /// Newest first, as the firmware inserts new files at index 0.
    files: Vec<File>,
    handles: [Handle; MAX_HANDLES],
    /// The Loader IO map's FreeUserFlash, which GETDEVICEINFO reports.
    reported_free: u32,
}

impl Default for Loader {
    fn default() -> Self {
        Self::new()
    }
}

/// A loader answer: status byte and the payload after it.
type Answer = (u8, Vec<u8>);

impl Loader {
    /// An empty flash with all handles free.
    pub fn new() -> Self {
        Self {
            files: Vec::new(),
            handles: Default::default(),
            reported_free: free_space(USER_SECTORS),
        }
    }

    /// Free user flash as GETDEVICEINFO reports it.
    pub fn free_user_flash(&self) -> u32 {
        self.reported_free
    }

    /// Number of files in the table.
    pub fn file_count(&self) -> usize {
        self.files.len()
    }

    /// Answer a loader system command: `b` is the telegram zero-padded to 128 bytes (type
    /// byte first), `len` its received length (WRITE takes its data from it). `None` when
    /// `op` is not one of the loader's. OPEN WRITE of a program name (`.rxe`, `.sys`, `.rtm`)
    /// is a linear write in the firmware; placement is not modelled, so both are the same.
    pub fn answer(
        &mut self,
        op: u8,
        b: &[u8; 128],
        len: usize,
        iface: Interface,
    ) -> Option<Answer> {
        let a = match op {
            op::OPEN_READ => self.open_read(name_field(b)),
            op::OPEN_WRITE => self.open_write(name_field(b), u32_at(b, 22), Kind::System),
            op::READ => self.read(b[2], u16_at(b, 3), iface),
            op::WRITE => self.write(b[2], &b[3..], len),
            op::CLOSE => self.close(b[2]),
            op::DELETE => self.delete(b),
            op::FIND_FIRST => self.find_first(name_field(b)),
            op::FIND_NEXT => self.find_next(b[2]),
            op::OPEN_WRITE_LINEAR => self.open_write(name_field(b), u32_at(b, 22), Kind::System),
            op::OPEN_WRITE_DATA => {
                if is_program_name(b) {
                    (Status::ILLEGAL_FILE_NAME.0, vec![0])
                } else {
                    self.open_write(name_field(b), u32_at(b, 22), Kind::Data)
                }
            }
            op::OPEN_APPEND_DATA => self.open_append(name_field(b)),
            op::DELETE_USER_FLASH => {
                self.delete_all();
                (Status::SUCCESS.0, vec![])
            }
            op::POLL_COMMAND_LENGTH => (Status::SUCCESS.0, vec![b[2], 0]),
            op::POLL_COMMAND => poll(b[2], b[3], iface),
            _ => return None,
        };
        Some(a)
    }

    /// A free handle, taken for `what`, with its lookup pattern.
    fn take_handle(&mut self, what: Use, pattern: Pattern) -> Option<u8> {
        let i = self
            .handles
            .iter()
            .position(|h| matches!(h.what, Use::Free))?;
        self.handles[i] = Handle {
            what,
            file: None,
            pattern: Some(pattern),
        };
        Some(i as u8)
    }

    fn free_handle(&mut self, h: u8) {
        if let Some(e) = self.handles.get_mut(usize::from(h)) {
            *e = Handle::default();
        }
    }

    /// The next file after the handle's current one that matches its pattern.
    fn next_match(&mut self, h: u8) -> Option<usize> {
        let e = &self.handles[usize::from(h)];
        let pattern = e.pattern.as_ref()?;
        let from = e.file.map_or(0, |i| i + 1);
        let hit = (from..self.files.len()).find(|&i| pattern.matches(&self.files[i].name))?;
        self.handles[usize::from(h)].file = Some(hit);
        Some(hit)
    }

    /// FW `dLoaderFind`: take a handle, check the name, find the first match. On success the
    /// handle stays taken as `what` and is on the file; on an error the handle (if any) is
    /// returned with the status so the caller can free it.
    fn find(&mut self, name: &[u8], what: Use) -> Result<(u8, usize), (u8, u8)> {
        let Some(h) = self.take_handle(what, Pattern::parse(name)) else {
            return Err((Status::NO_MORE_HANDLES.0, 0));
        };
        if name.len() > MAX_NAME_LEN {
            return Err((Status::ILLEGAL_FILE_NAME.0, h));
        }
        match self.next_match(h) {
            Some(i) => Ok((h, i)),
            None => Err((Status::FILE_NOT_FOUND.0, h)),
        }
    }

    /// Free a handle an error left taken (not for NO_MORE_HANDLES, which took none).
    fn drop_on_error(&mut self, st: u8, h: u8) {
        if st != Status::NO_MORE_HANDLES.0 {
            self.free_handle(h);
        }
    }

    fn open_read(&mut self, name: &[u8]) -> Answer {
        match self.find(name, Use::Reading { pos: 0 }) {
            Ok((h, i)) if self.files[i].size > 0 => {
                let n = self.files[i].data_size;
                (Status::SUCCESS.0, with_u32(h, n))
            }
            Ok((h, _)) => {
                self.free_handle(h);
                (Status::FILE_NOT_FOUND.0, with_u32(0, 0))
            }
            Err((st, h)) => {
                self.drop_on_error(st, h);
                (st, with_u32(h, 0))
            }
        }
    }

    fn find_first(&mut self, pattern: &[u8]) -> Answer {
        match self.find(pattern, Use::Searching) {
            Ok((h, i)) => (Status::SUCCESS.0, self.found(h, i)),
            Err((st, h)) => {
                self.drop_on_error(st, h);
                (st, not_found(h))
            }
        }
    }

    /// FIND NEXT continues an open search; the handle stays open after the last match (the
    /// client closes it).
    fn find_next(&mut self, h: u8) -> Answer {
        let Some(e) = self.handles.get(usize::from(h)) else {
            // The firmware indexes past its table here; say what that handle is.
            return (Status::ILLEGAL_HANDLE.0, not_found(h));
        };
        if !matches!(e.what, Use::Searching) {
            return (Status::FILE_NOT_FOUND.0, not_found(h));
        }
        match self.next_match(h) {
            Some(i) => (Status::SUCCESS.0, self.found(h, i)),
            None => (Status::FILE_NOT_FOUND.0, not_found(h)),
        }
    }

    /// handle · name[20] · file size u32.
    fn found(&self, h: u8, i: usize) -> Vec<u8> {
        let f = &self.files[i];
        let mut v = vec![h];
        v.extend_from_slice(&name20(&f.name));
        v.extend_from_slice(&f.size.to_le_bytes());
        v
    }

    /// FW `dLoaderCreateFileHeader` through `cLoaderCreateFile`.
    fn open_write(&mut self, name: &[u8], size: u32, kind: Kind) -> Answer {
        let (st, h) = match self.create(name, size, kind) {
            Ok(h) => {
                self.reported_free = self.live_free();
                (Status::SUCCESS.0, h)
            }
            Err((st, h)) => {
                self.drop_on_error(st, h);
                (st, h)
            }
        };
        (st, vec![h])
    }

    fn create(&mut self, name: &[u8], size: u32, kind: Kind) -> Result<u8, (u8, u8)> {
        let h = match self.find(name, Use::Lookup) {
            Ok((h, _)) => return Err((Status::FILE_EXISTS.0, h)),
            Err((status, h)) if status == Status::FILE_NOT_FOUND.0 => h,
            Err(e) => return Err(e),
        };
        let upper_name = upper(name);
        let downloads = || {
            self.handles.iter().filter_map(|e| match &e.what {
                Use::Writing(d) => Some(d),
                _ => None,
            })
        };
        let same_name = downloads().any(|d| {
            d.pending
                .as_ref()
                .is_some_and(|f| upper(&f.name) == upper_name)
        }) || self.handles.iter().any(|e| {
            matches!(e.what, Use::Writing(_))
                && e.file
                    .is_some_and(|i| upper(&self.files[i].name) == upper_name)
        });
        if same_name {
            return Err((Status::FILE_EXISTS.0, h));
        }
        let pending_system = downloads().filter(|d| d.kind == Kind::System).count();
        if self.files.len() + pending_system >= MAX_FILES {
            return Err((Status::NO_MORE_FILES.0, h));
        }
        if downloads().count() >= MAX_WRITE_BUFFERS {
            return Err((Status::NO_WRITE_BUFFERS.0, h));
        }
        if size > self.live_free() {
            return Err((Status::NO_SPACE.0, h));
        }
        let file = File {
            name: name.to_vec(),
            size,
            data_size: if kind == Kind::Data { 0 } else { size },
            data: Vec::new(),
            kind,
            sectors: file_sectors(size),
        };
        let mut d = Download {
            kind,
            remaining: size,
            overflow: false,
            pending: None,
        };
        let e = &mut self.handles[usize::from(h)];
        e.pattern = Some(Pattern::Full(upper_name));
        match kind {
            Kind::System => {
                d.pending = Some(file);
                e.what = Use::Writing(d);
            }
            Kind::Data => {
                e.what = Use::Writing(d);
                self.insert(file, h);
            }
        }
        Ok(h)
    }

    /// Put a file first in the table; open handles keep pointing at their files.
    fn insert(&mut self, file: File, h: u8) {
        self.files.insert(0, file);
        for e in &mut self.handles {
            if let Some(i) = e.file.as_mut() {
                *i += 1;
            }
        }
        self.handles[usize::from(h)].file = Some(0);
    }

    fn open_append(&mut self, name: &[u8]) -> Answer {
        let (h, i) = match self.find(name, Use::Lookup) {
            Ok(found) => found,
            Err((st, h)) => {
                self.drop_on_error(st, h);
                return (st, with_u32(h, 0));
            }
        };
        let busy = self
            .handles
            .iter()
            .any(|e| matches!(e.what, Use::Writing(_)) && e.file == Some(i));
        let f = &self.files[i];
        let st = if busy {
            Status::FILE_IS_BUSY.0
        } else if f.kind != Kind::Data {
            Status::APPEND_NOT_POSSIBLE.0
        } else if f.size <= f.data_size {
            Status::FILE_IS_FULL.0
        } else if self.download_count() >= MAX_WRITE_BUFFERS {
            Status::NO_WRITE_BUFFERS.0
        } else {
            Status::SUCCESS.0
        };
        if st != Status::SUCCESS.0 {
            self.free_handle(h);
            return (st, with_u32(h, 0));
        }
        let avail = f.size - f.data_size;
        let keep = f.data_size as usize;
        self.files[i].data.truncate(keep);
        self.handles[usize::from(h)].what = Use::Writing(Download {
            kind: Kind::Data,
            remaining: avail,
            overflow: false,
            pending: None,
        });
        (Status::SUCCESS.0, with_u32(h, avail))
    }

    fn download_count(&self) -> usize {
        self.handles
            .iter()
            .filter(|e| matches!(e.what, Use::Writing(_)))
            .count()
    }

    /// WRITE: the bytes after the handle, as many as the telegram carries.
    fn write(&mut self, h: u8, rest: &[u8], telegram_len: usize) -> Answer {
        let want = telegram_len.saturating_sub(3).min(rest.len());
        let Some(Handle {
            what: Use::Writing(d),
            file,
            ..
        }) = self.handles.get_mut(usize::from(h))
        else {
            return (Status::ILLEGAL_HANDLE.0, with_u16(h, 0));
        };
        let mut n = want as u32;
        if n > d.remaining {
            n = d.remaining;
            d.overflow = true;
        }
        let bytes = &rest[..n as usize];
        d.remaining -= n;
        match (&mut d.pending, file) {
            (Some(f), _) => f.data.extend_from_slice(bytes),
            (None, Some(i)) => {
                if let Some(f) = self.files.get_mut(*i) {
                    f.data.extend_from_slice(bytes);
                }
            }
            (None, None) => {}
        }
        let st = if d.overflow {
            Status::EOF_EXPECTED.0
        } else {
            Status::SUCCESS.0
        };
        (st, with_u16(h, n as u16))
    }

    /// READ: `n` bytes asked; the answer always carries `n` in its count field and `n` data
    /// bytes (zero-padded past the end of the file), but no more than one telegram of the
    /// interface holds: 58 on USB, 122 on Bluetooth (the firmware's multi-packet Bluetooth
    /// transfer is not modelled, and no reply may outgrow the interface's buffer).
    fn read(&mut self, h: u8, n: u16, iface: Interface) -> Answer {
        let carried = usize::from(n).min(iface.buffer_len() - 6);
        let mut v = with_u16(h, n);
        let start = v.len();
        v.resize(start + carried, 0);
        let Some(Handle {
            what: Use::Reading { pos },
            file: Some(i),
            ..
        }) = self.handles.get_mut(usize::from(h))
        else {
            return (Status::ILLEGAL_HANDLE.0, v);
        };
        let Some(f) = self.files.get(*i) else {
            return (Status::ILLEGAL_HANDLE.0, v);
        };
        let end = (f.data_size as usize).min(f.data.len());
        let from = (*pos as usize).min(end);
        let got = (end - from).min(carried);
        v[start..start + got].copy_from_slice(&f.data[from..from + got]);
        *pos += got as u32;
        let st = if got < carried {
            Status::END_OF_FILE.0
        } else {
            Status::SUCCESS.0
        };
        (st, v)
    }

    /// FW `dLoaderCloseHandle`.
    fn close(&mut self, h: u8) -> Answer {
        let Some(e) = self.handles.get_mut(usize::from(h)) else {
            // Past the table: the firmware returns the handle with no error bits.
            return (Status::SUCCESS.0, vec![h]);
        };
        let taken = std::mem::take(e);
        match taken.what {
            Use::Free => return (Status::HANDLE_ALREADY_CLOSED.0, vec![h]),
            Use::Writing(d) => match (d.kind, d.pending) {
                (Kind::Data, _) => {
                    if let Some(f) = taken.file.and_then(|i| self.files.get_mut(i)) {
                        f.data_size = f.size - d.remaining;
                    }
                }
                (Kind::System, Some(f)) if !d.overflow && d.remaining == 0 => {
                    self.insert(f, h);
                    self.free_handle(h);
                }
                // Incomplete or overflowed: the firmware drops it and still says success.
                (Kind::System, _) => {}
            },
            _ => {}
        }
        (Status::SUCCESS.0, vec![h])
    }

    /// DELETE: status · the requested name as 20 bytes.
    fn delete(&mut self, b: &[u8; 128]) -> Answer {
        let echo = name20(&b[2..22]);
        let st = match self.find(name_field(b), Use::Lookup) {
            Ok((h, i)) => {
                let busy = self.handles.iter().enumerate().any(|(j, e)| {
                    j != usize::from(h)
                        && e.file == Some(i)
                        && matches!(e.what, Use::Reading { .. } | Use::Writing(_))
                });
                self.free_handle(h);
                if busy {
                    Status::FILE_IS_BUSY.0
                } else {
                    self.remove(i);
                    Status::SUCCESS.0
                }
            }
            Err((st, h)) => {
                self.drop_on_error(st, h);
                st
            }
        };
        self.reported_free = self.live_free();
        (st, echo.to_vec())
    }

    fn remove(&mut self, i: usize) {
        self.files.remove(i);
        for e in &mut self.handles {
            match e.file {
                // A search standing on the deleted file keeps its index (FW
                // `dLoaderDeleteFilePtr`), so it skips the file that moves into it.
                Some(j) if j > i => e.file = Some(j - 1),
                _ => {}
            }
        }
    }

    /// DELETE USER FLASH: every handle closed, every file gone.
    fn delete_all(&mut self) {
        *self = Self::new();
    }

    /// Free flash now, counting files being written.
    fn live_free(&self) -> u32 {
        let used: u32 = self
            .files
            .iter()
            .map(|f| f.sectors)
            .chain(self.handles.iter().filter_map(|e| match &e.what {
                Use::Writing(Download {
                    pending: Some(f), ..
                }) => Some(f.sectors),
                _ => None,
            }))
            .sum();
        free_space(USER_SECTORS.saturating_sub(used))
    }
}

/// Sectors a file of `size` bytes takes with its header and sector table (FW
/// `dLoaderCreateFileHeader`).
fn file_sectors(size: u32) -> u32 {
    let mut total = u64::from(size) + u64::from(HEADER_FIXED);
    let first = (total - 1) >> 8;
    total += first << 1;
    let extra = ((total - 1) >> 8) - first;
    total += extra << 1;
    (((total - 1) >> 8) + 1).min(u64::from(u32::MAX)) as u32
}

/// Bytes a file could have in `sectors` free sectors (FW `dLoaderCalcFreeFileSpace`).
fn free_space(sectors: u32) -> u32 {
    if sectors == 0 {
        return 0;
    }
    let mut table = sectors - 1;
    if ((table << 1) + HEADER_FIXED) & (SECTOR_SIZE - 1) < 4 {
        table = table.saturating_sub(1);
    }
    let header = (HEADER_FIXED + (table << 1)).next_multiple_of(4);
    (sectors * SECTOR_SIZE).saturating_sub(header)
}

/// POLL (0xA2): no program fills the poll buffers, so every answer holds no bytes; asking
/// for more than one reply can carry is the firmware's 0x8A with an empty answer.
fn poll(buf: u8, n: u8, iface: Interface) -> Answer {
    let max = match iface {
        Interface::Usb => 57,
        Interface::Bluetooth => 121,
    };
    if n > max {
        return (Status::UNDEFINED_ERROR.0, vec![buf, 0]);
    }
    let mut v = vec![buf, 0];
    v.resize(2 + usize::from(n), 0);
    (Status::SUCCESS.0, v)
}

/// The name field at telegram bytes 2…: up to the first NUL (it may run past 20 bytes into
/// what follows, as the firmware's `strlen` does, which makes the name illegal).
fn name_field(b: &[u8; 128]) -> &[u8] {
    let raw = &b[2..];
    let end = raw.iter().position(|&c| c == 0).unwrap_or(raw.len());
    &raw[..end]
}

/// `.RXE`, `.SYS` or `.RTM` after the name's first character (FW `cCommCheckSysFileType`).
fn is_program_name(b: &[u8; 128]) -> bool {
    let tail = upper(name_field(b).get(1..).unwrap_or_default());
    [&b".RXE"[..], b".SYS", b".RTM"]
        .iter()
        .any(|ext| contains(&tail, ext))
}

/// A name as the 20-byte NUL-padded field (FW `dLoaderCopyFileName`: bytes up to the first
/// NUL, then zeros).
fn name20(name: &[u8]) -> [u8; 20] {
    let mut out = [0u8; 20];
    for (o, &c) in out.iter_mut().zip(name.iter().take_while(|&&c| c != 0)) {
        *o = c;
    }
    out
}

/// handle · 24 zero bytes (FIND error answer).
fn not_found(h: u8) -> Vec<u8> {
    let mut v = vec![h];
    v.resize(25, 0);
    v
}

fn with_u32(h: u8, n: u32) -> Vec<u8> {
    let mut v = vec![h];
    v.extend_from_slice(&n.to_le_bytes());
    v
}

fn with_u16(h: u8, n: u16) -> Vec<u8> {
    let mut v = vec![h];
    v.extend_from_slice(&n.to_le_bytes());
    v
}

fn u16_at(b: &[u8; 128], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

fn u32_at(b: &[u8; 128], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Send one system telegram (`01 op …`) and return the full reply `02 op status …`.
    fn ask_on(l: &mut Loader, iface: Interface, t: &[u8]) -> Vec<u8> {
        let mut b = [0u8; 128];
        b[..t.len()].copy_from_slice(t);
        let (st, payload) = l.answer(t[1], &b, t.len(), iface).expect("a loader opcode");
        let mut r = vec![0x02, t[1], st];
        r.extend_from_slice(&payload);
        r
    }

    fn ask(l: &mut Loader, t: &[u8]) -> Vec<u8> {
        ask_on(l, Interface::Bluetooth, t)
    }

    /// `01 op name[20]` plus optional trailing bytes.
    fn named(op: u8, name: &str, tail: &[u8]) -> Vec<u8> {
        let mut t = vec![0x01, op];
        let mut f = [0u8; 20];
        f[..name.len()].copy_from_slice(name.as_bytes());
        t.extend_from_slice(&f);
        t.extend_from_slice(tail);
        t
    }

    fn open_write(l: &mut Loader, op: u8, name: &str, size: u32) -> Vec<u8> {
        ask(l, &named(op, name, &size.to_le_bytes()))
    }

    fn write(l: &mut Loader, h: u8, data: &[u8]) -> Vec<u8> {
        let mut t = vec![0x01, 0x83, h];
        t.extend_from_slice(data);
        ask(l, &t)
    }

    /// Write a whole system file and close it.
    fn put(l: &mut Loader, name: &str, data: &[u8]) {
        let r = open_write(l, 0x81, name, data.len() as u32);
        assert_eq!(r[2], Status::SUCCESS.0, "open write {name}: {r:02X?}");
        let h = r[3];
        for chunk in data.chunks(100) {
            assert_eq!(write(l, h, chunk)[2], Status::SUCCESS.0);
        }
        assert_eq!(ask(l, &[0x01, 0x84, h]), vec![0x02, 0x84, 0, h]);
    }

    /// Every name FIND FIRST/NEXT gives for a pattern, closing the search.
    fn names(l: &mut Loader, pattern: &str) -> Vec<(String, u32)> {
        let mut out = Vec::new();
        let mut r = ask(l, &named(0x86, pattern, &[]));
        assert_eq!(r.len(), 28);
        let h = r[3];
        while r[2] == Status::SUCCESS.0 {
            let name = r[4..24].iter().take_while(|&&c| c != 0).map(|&c| c as char);
            let size = u32::from_le_bytes([r[24], r[25], r[26], r[27]]);
            out.push((name.collect(), size));
            r = ask(l, &[0x01, 0x87, h]);
            assert_eq!(r.len(), 28);
        }
        if !out.is_empty() {
            assert_eq!(ask(l, &[0x01, 0x84, h])[2], Status::SUCCESS.0);
        }
        out
    }

    #[test]
    fn an_empty_flash_answers_with_full_length_errors() {
        let mut l = Loader::new();
        let mut want = vec![0x02, 0x86, 0x87, 0x00];
        want.resize(28, 0);
        assert_eq!(ask(&mut l, &named(0x86, "*.*", &[])), want);
        assert_eq!(
            ask(&mut l, &named(0x80, "nothing.txt", &[])),
            vec![0x02, 0x80, 0x87, 0, 0, 0, 0, 0]
        );
        let mut del = vec![0x02, 0x85, 0x87];
        del.extend_from_slice(&name20(b"nothing.txt"));
        assert_eq!(ask(&mut l, &named(0x85, "nothing.txt", &[])), del);
        assert_eq!(
            ask(&mut l, &[0x01, 0x84, 0x00]),
            vec![0x02, 0x84, 0x88, 0x00]
        );
        // Past the handle table the firmware does not check: success.
        assert_eq!(
            ask(&mut l, &[0x01, 0x84, 0xFF]),
            vec![0x02, 0x84, 0x00, 0xFF]
        );
        assert_eq!(
            ask(&mut l, &[0x01, 0x82, 3, 4, 0]),
            vec![0x02, 0x82, 0x93, 3, 4, 0, 0, 0, 0, 0]
        );
        assert_eq!(write(&mut l, 5, b"ab"), vec![0x02, 0x83, 0x93, 5, 0, 0]);
        assert_eq!(
            ask(&mut l, &[0x01, 0x87, 0x00])[..4],
            [0x02, 0x87, 0x87, 0x00]
        );
        assert_eq!(
            ask(&mut l, &[0x01, 0x87, 0x20])[..4],
            [0x02, 0x87, 0x93, 0x20]
        );
        assert_eq!(
            ask(&mut l, &named(0x8C, "log.dat", &[])),
            vec![0x02, 0x8C, 0x87, 0, 0, 0, 0, 0]
        );
        assert_eq!(ask(&mut l, &[0x01, 0xA0]), vec![0x02, 0xA0, 0x00]);
        assert_eq!(l.free_user_flash(), free_space(USER_SECTORS));
        // No lookup left a handle taken.
        assert!(l.handles.iter().all(|h| matches!(h.what, Use::Free)));
    }

    #[test]
    fn a_written_file_reads_back_and_is_found() {
        let mut l = Loader::new();
        let before = l.free_user_flash();
        let r = open_write(&mut l, 0x81, "Hello.txt", 10);
        assert_eq!(r, vec![0x02, 0x81, 0x00, 0x00]);
        assert!(
            l.free_user_flash() < before,
            "free flash goes down on create"
        );
        assert_eq!(write(&mut l, 0, b"0123"), vec![0x02, 0x83, 0, 0, 4, 0]);
        // Not a file until it is closed.
        assert_eq!(names(&mut l, "*.*"), vec![]);
        assert_eq!(write(&mut l, 0, b"456789"), vec![0x02, 0x83, 0, 0, 6, 0]);
        assert_eq!(ask(&mut l, &[0x01, 0x84, 0]), vec![0x02, 0x84, 0, 0]);
        assert_eq!(names(&mut l, "*.*"), vec![("Hello.txt".to_string(), 10)]);
        // Names match without regard to case.
        let r = ask(&mut l, &named(0x80, "HELLO.TXT", &[]));
        assert_eq!(r, vec![0x02, 0x80, 0x00, 0x00, 10, 0, 0, 0]);
        let r = ask(&mut l, &[0x01, 0x82, 0, 4, 0]);
        assert_eq!(r, [&[0x02, 0x82, 0, 0, 4, 0][..], b"0123"].concat());
        // Past the end: END OF FILE, the requested count, zero padding.
        let r = ask(&mut l, &[0x01, 0x82, 0, 10, 0]);
        assert_eq!(
            r,
            [&[0x02, 0x82, 0x85, 0, 10, 0][..], b"456789", &[0; 4]].concat()
        );
        assert_eq!(ask(&mut l, &[0x01, 0x84, 0])[2], 0);
    }

    #[test]
    fn reads_carry_at_most_one_telegram_58_bytes_on_usb_122_on_bluetooth() {
        let mut l = Loader::new();
        let data: Vec<u8> = (0..200u8).collect();
        put(&mut l, "big.bin", &data);
        let h = ask(&mut l, &named(0x80, "big.bin", &[]))[3];
        let r = ask_on(&mut l, Interface::Usb, &[0x01, 0x82, h, 100, 0]);
        assert_eq!(r.len(), 64);
        assert_eq!(
            &r[2..6],
            &[0x00, h, 100, 0],
            "the count field says what was asked"
        );
        assert_eq!(&r[6..], &data[..58]);
        let r = ask_on(&mut l, Interface::Bluetooth, &[0x01, 0x82, h, 142, 0]);
        assert_eq!(
            (r.len(), r[2]),
            (128, 0x00),
            "one Bluetooth telegram at most"
        );
        assert_eq!(&r[6..], &data[58..180]);
    }

    #[test]
    fn closing_an_unfinished_file_discards_it_with_success() {
        let mut l = Loader::new();
        let h = open_write(&mut l, 0x81, "part.txt", 50)[3];
        write(&mut l, h, b"only this");
        assert_eq!(ask(&mut l, &[0x01, 0x84, h]), vec![0x02, 0x84, 0, h]);
        assert_eq!(names(&mut l, "*.*"), vec![]);
        // The sectors come back with the next create or delete.
        assert_eq!(ask(&mut l, &named(0x85, "part.txt", &[]))[2], 0x87);
        assert_eq!(l.free_user_flash(), free_space(USER_SECTORS));
    }

    #[test]
    fn writing_past_the_declared_size_is_eof_expected() {
        let mut l = Loader::new();
        let h = open_write(&mut l, 0x81, "short.txt", 3)[3];
        assert_eq!(write(&mut l, h, b"abcde"), vec![0x02, 0x83, 0x84, h, 3, 0]);
        assert_eq!(write(&mut l, h, b"f"), vec![0x02, 0x83, 0x84, h, 0, 0]);
        ask(&mut l, &[0x01, 0x84, h]);
        assert_eq!(
            names(&mut l, "*.*"),
            vec![],
            "an overflowed file is dropped"
        );
    }

    #[test]
    fn names_are_checked_like_the_firmware() {
        let mut l = Loader::new();
        put(&mut l, "a.txt", b"x");
        let r = open_write(&mut l, 0x81, "A.TXT", 5);
        assert_eq!(r, vec![0x02, 0x81, 0x8F, 0x00], "exists, whatever the case");
        let h = open_write(&mut l, 0x81, "b.txt", 5)[3];
        assert_eq!(
            open_write(&mut l, 0x81, "B.txt", 5)[2],
            0x8F,
            "being written"
        );
        ask(&mut l, &[0x01, 0x84, h]);
        let long = "abcdefghijklmno.txt"; // 19 characters: the longest legal name
        assert_eq!(open_write(&mut l, 0x81, long, 1)[2], 0x00);
        let mut t = vec![0x01, 0x81];
        t.extend_from_slice(b"abcdefghijklmnop.txt"); // 20: no NUL in the field
        t.extend_from_slice(&1u32.to_le_bytes());
        assert_eq!(ask(&mut l, &t)[2], 0x92);
        assert_eq!(
            open_write(&mut l, 0x8B, "prog.rxe", 10),
            vec![0x02, 0x8B, 0x92, 0x00],
            "a data file may not have a program name"
        );
    }

    #[test]
    fn patterns_select_like_the_firmware() {
        let mut l = Loader::new();
        for n in ["a.txt", "b.rxe", "abc.txt", "c.log"] {
            put(&mut l, n, b"12");
        }
        let got = |l: &mut Loader, p: &str| -> Vec<String> {
            names(l, p).into_iter().map(|(n, _)| n).collect()
        };
        // Newest first, as the firmware inserts new files at the top of its table.
        assert_eq!(got(&mut l, "*.*"), ["c.log", "abc.txt", "b.rxe", "a.txt"]);
        assert_eq!(got(&mut l, "*.txt"), ["abc.txt", "a.txt"]);
        assert_eq!(got(&mut l, "a.*"), ["a.txt"]);
        assert_eq!(got(&mut l, "ABC.TXT"), ["abc.txt"]);
        assert_eq!(got(&mut l, "x.*"), Vec::<String>::new());
    }

    #[test]
    fn handles_and_write_buffers_run_out() {
        let mut l = Loader::new();
        put(&mut l, "f.txt", b"1");
        for i in 0..MAX_HANDLES {
            let r = ask(&mut l, &named(0x86, "*.*", &[]));
            assert_eq!(r[2..4], [0x00, i as u8]);
        }
        let mut want = vec![0x02, 0x86, 0x81, 0x00];
        want.resize(28, 0);
        assert_eq!(ask(&mut l, &named(0x86, "*.*", &[])), want);
        assert_eq!(ask(&mut l, &named(0x80, "f.txt", &[]))[2], 0x81);
        for h in 0..MAX_HANDLES as u8 {
            assert_eq!(ask(&mut l, &[0x01, 0x84, h])[2], 0x00);
        }
        for i in 0..MAX_WRITE_BUFFERS {
            assert_eq!(open_write(&mut l, 0x81, &format!("w{i}.txt"), 4)[2], 0x00);
        }
        assert_eq!(open_write(&mut l, 0x81, "w9.txt", 4)[2], 0x8C);
    }

    #[test]
    fn data_files_grow_and_append() {
        let mut l = Loader::new();
        let h = open_write(&mut l, 0x8B, "log.dat", 100)[3];
        assert_eq!(write(&mut l, h, b"0123456789")[2], 0x00);
        assert_eq!(ask(&mut l, &[0x01, 0x84, h])[2], 0x00);
        let r = ask(&mut l, &named(0x80, "log.dat", &[]));
        assert_eq!(
            &r[2..8],
            &[0x00, 0x00, 10, 0, 0, 0],
            "readable: what was written"
        );
        assert_eq!(names(&mut l, "*.dat"), vec![("log.dat".to_string(), 100)]);
        // A reader does not stop an append (only another append does).
        let r = ask(&mut l, &named(0x8C, "log.dat", &[]));
        assert_eq!(&r[2..8], &[0x00, 0x01, 90, 0, 0, 0]);
        let r = ask(&mut l, &named(0x8C, "log.dat", &[]));
        assert_eq!(&r[2..8], &[0x8B, 0x02, 0, 0, 0, 0], "second append: busy");
        ask(&mut l, &[0x01, 0x84, 0x00]);
        write(&mut l, 1, b"abc");
        ask(&mut l, &[0x01, 0x84, 0x01]);
        let h = ask(&mut l, &named(0x80, "log.dat", &[]))[3];
        let r = ask(&mut l, &[0x01, 0x82, h, 13, 0]);
        assert_eq!(&r[6..], b"0123456789abc");
        ask(&mut l, &[0x01, 0x84, h]);
        put(&mut l, "sys.txt", b"x");
        assert_eq!(ask(&mut l, &named(0x8C, "sys.txt", &[]))[2], 0x8D);
    }

    #[test]
    fn delete_frees_flash_unless_the_file_is_open() {
        let mut l = Loader::new();
        let empty = l.free_user_flash();
        put(&mut l, "a.txt", &[7; 600]);
        let used = l.free_user_flash();
        // 3 sectors, less the 8 bytes of sector table the smaller rest no longer needs.
        assert_eq!(empty - used, 3 * 256 - 8);
        let h = ask(&mut l, &named(0x80, "a.txt", &[]))[3];
        let r = ask(&mut l, &named(0x85, "a.txt", &[]));
        assert_eq!((r.len(), r[2]), (23, 0x8B));
        ask(&mut l, &[0x01, 0x84, h]);
        let mut want = vec![0x02, 0x85, 0x00];
        want.extend_from_slice(&name20(b"a.txt"));
        assert_eq!(ask(&mut l, &named(0x85, "a.txt", &[])), want);
        assert_eq!(l.free_user_flash(), empty);
        assert_eq!(l.file_count(), 0);
    }

    #[test]
    fn the_flash_holds_exactly_its_free_space() {
        let mut l = Loader::new();
        let free = l.free_user_flash();
        assert_eq!(open_write(&mut l, 0x81, "too.big", free + 1)[2], 0x82);
        assert_eq!(open_write(&mut l, 0x81, "fits.bin", free)[2], 0x00);
        assert_eq!(l.free_user_flash(), 0);
        assert_eq!(ask(&mut l, &[0x01, 0xA0]), vec![0x02, 0xA0, 0x00]);
        assert_eq!(l.free_user_flash(), free);
        assert!(l.handles.iter().all(|h| matches!(h.what, Use::Free)));
    }

    #[test]
    fn poll_buffers_are_empty_without_a_program() {
        let mut l = Loader::new();
        assert_eq!(ask(&mut l, &[0x01, 0xA1, 0x00]), vec![0x02, 0xA1, 0, 0, 0]);
        assert_eq!(ask(&mut l, &[0x01, 0xA1, 0x01]), vec![0x02, 0xA1, 0, 1, 0]);
        let r = ask_on(&mut l, Interface::Usb, &[0x01, 0xA2, 0x00, 57]);
        assert_eq!((r.len(), &r[..5]), (62, &[0x02, 0xA2, 0, 0, 0][..]));
        let r = ask_on(&mut l, Interface::Usb, &[0x01, 0xA2, 0x00, 58]);
        assert_eq!(r, vec![0x02, 0xA2, 0x8A, 0, 0]);
        let r = ask_on(&mut l, Interface::Bluetooth, &[0x01, 0xA2, 0x01, 121]);
        assert_eq!((r.len(), r[2]), (126, 0));
    }

    /// One loader telegram drawn from a small alphabet, so names collide and handles repeat.
    fn telegram() -> impl proptest::strategy::Strategy<Value = Vec<u8>> {
        use proptest::prelude::*;
        const NAMES: [&str; 7] = ["a.txt", "B.TXT", "log.dat", "p.rxe", "*.*", "*.txt", "a.*"];
        let name = (0..NAMES.len()).prop_map(|i| NAMES[i]);
        prop_oneof![
            (
                prop::sample::select(vec![0x80u8, 0x85, 0x86, 0x8C]),
                name.clone()
            )
                .prop_map(|(op, n)| named(op, n, &[])),
            (
                prop::sample::select(vec![0x81u8, 0x89, 0x8B]),
                name,
                0u32..300
            )
                .prop_map(|(op, n, size)| named(op, n, &size.to_le_bytes())),
            (0u8..20, prop::collection::vec(any::<u8>(), 0..125)).prop_map(|(h, d)| {
                let mut t = vec![0x01, 0x83, h];
                t.extend_from_slice(&d);
                t
            }),
            (0u8..20, 0u16..300).prop_map(|(h, n)| {
                let [lo, hi] = n.to_le_bytes();
                vec![0x01, 0x82, h, lo, hi]
            }),
            (prop::sample::select(vec![0x84u8, 0x87]), 0u8..20)
                .prop_map(|(op, h)| vec![0x01, op, h]),
            Just(vec![0x01, 0xA0]),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 256,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x10ad),
            failure_persistence: None,
            ..proptest::prelude::ProptestConfig::default()
        })]
        #[test]
        fn any_command_sequence_keeps_reply_sizes_and_flash_accounting(
            seq in proptest::collection::vec((telegram(), proptest::bool::ANY), 1..60)
        ) {
            let mut l = Loader::new();
            let empty = l.free_user_flash();
            for (t, usb) in seq {
                let iface = if usb { Interface::Usb } else { Interface::Bluetooth };
                let r = ask_on(&mut l, iface, &t);
                let want = match t[1] {
                    0x80 | 0x8C => 8,
                    0x81 | 0x84 | 0x89 | 0x8B => 4,
                    0x82 => {
                        let n = usize::from(u16::from_le_bytes([t[3], t[4]]));
                        6 + if usb { n.min(58) } else { n.min(122) }
                    }
                    0x83 => 6,
                    0x85 => 23,
                    0x86 | 0x87 => 28,
                    _ => 3,
                };
                proptest::prop_assert_eq!(r.len(), want, "reply {:02X?} to {:02X?}", r, t);
                proptest::prop_assert!(l.free_user_flash() <= empty);
                proptest::prop_assert!(l.live_free() <= empty);
                let sectors: u32 = l.files.iter().map(|f| f.sectors).sum();
                proptest::prop_assert!(sectors <= USER_SECTORS);
                for f in &l.files {
                    proptest::prop_assert!(f.data_size <= f.size);
                    proptest::prop_assert!(f.data.len() <= f.size as usize);
                }
            }
            ask(&mut l, &[0x01, 0xA0]);
            proptest::prop_assert_eq!(l.free_user_flash(), empty);
            proptest::prop_assert!(l.handles.iter().all(|h| matches!(h.what, Use::Free)));
        }
    }
}
