//! [`Name`]: the NUL-padded byte strings of the protocol (file names, module patterns, brick
//! names), kept as bytes because the wire can carry any byte.

use std::fmt;

/// A protocol string without its NUL padding: a program or sound file name, a FIND pattern,
/// a module name or the brick name.
///
/// It holds bytes, not a `String`, so that the brick side can decode whatever arrived; use
/// [`Name::to_string_lossy`] or `Display` to show it. Build one from a `&str`:
/// `Name::from("wander.rxe")`. Length limits are checked when a request or reply is encoded
/// (19 bytes for 20-byte fields, 15 for the brick name).
#[derive(Clone, PartialEq, Eq, Hash, Default)]
pub struct Name(pub Vec<u8>);

impl Name {
    /// The bytes, without padding.
    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }

    /// The bytes as text, with invalid UTF-8 replaced.
    pub fn to_string_lossy(&self) -> String {
        String::from_utf8_lossy(&self.0).into_owned()
    }

    /// Number of bytes.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True for the empty name.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Reads a fixed-size field: the bytes up to the first NUL (all of them if there is none).
    pub(crate) fn from_field(field: &[u8]) -> Name {
        let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
        Name(field[..end].to_vec())
    }

    /// Appends the name NUL-padded to `width` bytes. The caller has checked `len() <= width`.
    pub(crate) fn put_field(&self, width: usize, buf: &mut Vec<u8>) {
        let n = self.0.len().min(width);
        buf.extend_from_slice(&self.0[..n]);
        buf.resize(buf.len() + (width - n), 0);
    }
}

impl From<&str> for Name {
    fn from(s: &str) -> Self {
        Name(s.as_bytes().to_vec())
    }
}

impl From<String> for Name {
    fn from(s: String) -> Self {
        Name(s.into_bytes())
    }
}

impl From<Vec<u8>> for Name {
    fn from(v: Vec<u8>) -> Self {
        Name(v)
    }
}

impl From<&[u8]> for Name {
    fn from(v: &[u8]) -> Self {
        Name(v.to_vec())
    }
}

impl fmt::Display for Name {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&String::from_utf8_lossy(&self.0))
    }
}

impl fmt::Debug for Name {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Name({:?})", String::from_utf8_lossy(&self.0))
    }
}
