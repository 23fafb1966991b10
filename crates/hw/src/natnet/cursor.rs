//! A bounds-checked little-endian cursor: every read returns `Result`, nothing indexes.
//!
//! Used for the parts of NatNet this module decodes itself (the connect and echo messages,
//! the rigid-body marker list of a MODELDEF); frames, model definitions and SERVERINFO go
//! through the `natnet` crate's own checked reader.

use super::NatNetError;
use super::message::MessageKind;

/// Reads fields front to back from a payload; offsets in errors are payload offsets.
#[derive(Debug, Clone)]
pub(crate) struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    message: MessageKind,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(data: &'a [u8], message: MessageKind) -> Cursor<'a> {
        Cursor {
            data,
            pos: 0,
            message,
        }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], NatNetError> {
        let bytes = self
            .pos
            .checked_add(n)
            .and_then(|end| self.data.get(self.pos..end));
        match bytes {
            Some(b) => {
                self.pos += n;
                Ok(b)
            }
            None => Err(NatNetError::Truncated {
                message: self.message,
                offset: self.pos,
                needed: n,
                available: self.remaining(),
            }),
        }
    }

    pub(crate) fn array<const N: usize>(&mut self) -> Result<[u8; N], NatNetError> {
        let bytes = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    pub(crate) fn u8(&mut self) -> Result<u8, NatNetError> {
        Ok(u8::from_le_bytes(self.array()?))
    }

    pub(crate) fn i32(&mut self) -> Result<i32, NatNetError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    pub(crate) fn u64(&mut self) -> Result<u64, NatNetError> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    pub(crate) fn f32(&mut self) -> Result<f32, NatNetError> {
        Ok(f32::from_le_bytes(self.array()?))
    }

    pub(crate) fn vec3(&mut self) -> Result<[f32; 3], NatNetError> {
        Ok([self.f32()?, self.f32()?, self.f32()?])
    }

    /// A count of entries of at least `min_entry` bytes each: negative, or more than the
    /// bytes left can hold, is an error, so a hostile count never reaches an allocation.
    pub(crate) fn count(&mut self, min_entry: usize) -> Result<usize, NatNetError> {
        let offset = self.pos;
        let raw = self.i32()?;
        let available = self.remaining();
        match usize::try_from(raw) {
            Ok(n) if n.saturating_mul(min_entry.max(1)) <= available => Ok(n),
            Ok(n) => Err(NatNetError::ImplausibleCount {
                message: self.message,
                count: n as u64,
                available,
            }),
            Err(_) => Err(NatNetError::NegativeCount {
                message: self.message,
                count: i64::from(raw),
                offset,
            }),
        }
    }

    /// A NUL-terminated string (lossy UTF-8), consuming the NUL.
    pub(crate) fn cstr(&mut self) -> Result<String, NatNetError> {
        let start = self.pos;
        let rest = self.data.get(start..).unwrap_or_default();
        let len = rest
            .iter()
            .position(|&b| b == 0)
            .ok_or(NatNetError::Unterminated {
                message: self.message,
                offset: start,
            })?;
        let bytes = self.take(len)?;
        self.take(1)?;
        Ok(String::from_utf8_lossy(bytes).into_owned())
    }

    /// A fixed-width string field: text up to the first NUL, the rest of the field skipped.
    pub(crate) fn fixed_cstr(&mut self, width: usize) -> Result<String, NatNetError> {
        let field = self.take(width)?;
        let len = field.iter().position(|&b| b == 0).unwrap_or(field.len());
        Ok(String::from_utf8_lossy(field.get(..len).unwrap_or_default()).into_owned())
    }

    /// `Err` when bytes are left over.
    pub(crate) fn finish(&self) -> Result<(), NatNetError> {
        match self.remaining() {
            0 => Ok(()),
            remaining => Err(NatNetError::TrailingBytes {
                message: self.message,
                remaining,
            }),
        }
    }
}

/// Appends little-endian fields.
#[derive(Debug, Default, Clone)]
pub(crate) struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    pub(crate) fn new() -> Writer {
        Writer::default()
    }

    pub(crate) fn bytes(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }

    pub(crate) fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub(crate) fn i32(&mut self, v: i32) {
        self.bytes(&v.to_le_bytes());
    }

    pub(crate) fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }

    pub(crate) fn f32(&mut self, v: f32) {
        self.bytes(&v.to_le_bytes());
    }

    pub(crate) fn vec3(&mut self, v: [f32; 3]) {
        for x in v {
            self.f32(x);
        }
    }

    /// `s` and a NUL; `Err` if `s` contains a NUL itself.
    pub(crate) fn cstr(
        &mut self,
        s: &str,
        message: MessageKind,
        field: &'static str,
    ) -> Result<(), NatNetError> {
        if s.as_bytes().contains(&0) {
            return Err(NatNetError::Invalid {
                message,
                field,
                reason: "contains a NUL byte",
            });
        }
        self.bytes(s.as_bytes());
        self.u8(0);
        Ok(())
    }

    /// `s` NUL-padded to `width` bytes; `Err` if it does not fit with its NUL.
    pub(crate) fn fixed_cstr(
        &mut self,
        s: &str,
        width: usize,
        message: MessageKind,
        field: &'static str,
    ) -> Result<(), NatNetError> {
        let b = s.as_bytes();
        if b.contains(&0) {
            return Err(NatNetError::Invalid {
                message,
                field,
                reason: "contains a NUL byte",
            });
        }
        if b.len() >= width {
            return Err(NatNetError::TooLong {
                message,
                field,
                length: b.len(),
                max: width.saturating_sub(1),
            });
        }
        self.bytes(b);
        self.buf.resize(self.buf.len() + (width - b.len()), 0);
        Ok(())
    }

    pub(crate) fn into_vec(self) -> Vec<u8> {
        self.buf
    }
}
