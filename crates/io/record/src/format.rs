//! The MCAP records this crate writes and reads itself (spec: mcap.dev/spec): opcodes, and the
//! little-endian, length-prefixed encoding of their fields.

/// The magic at both ends of a file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

pub(crate) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Opcode and length, before every record's body.
pub(crate) const RECORD_PREFIX: usize = 1 + 8;
/// A message record's fields before its data: channel, sequence, log time, publish time.
pub(crate) const MESSAGE_HEADER: usize = 2 + 4 + 8 + 8;
/// The footer record's body: summary start, summary offset start, summary CRC.
pub(crate) const FOOTER_BODY: usize = 8 + 8 + 4;

/// Builds a record body in a buffer.
pub(crate) struct Enc<'a>(pub &'a mut Vec<u8>);

impl Enc<'_> {
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.0.extend_from_slice(v);
        self
    }
    /// A string: u32 byte length, then UTF-8.
    pub fn str(&mut self, v: &str) -> &mut Self {
        self.u32(v.len() as u32).bytes(v.as_bytes())
    }
    /// A u32 byte length to patch later (maps and arrays); returns its position.
    pub fn len_placeholder(&mut self) -> usize {
        let at = self.0.len();
        self.u32(0);
        at
    }
    /// Patches the u32 length at `at` to the bytes written after it.
    pub fn patch_len(&mut self, at: usize) {
        let n = (self.0.len() - at - 4) as u32;
        self.0[at..at + 4].copy_from_slice(&n.to_le_bytes());
    }
    /// Starts a record: opcode and a length to patch with [`Enc::end_record`].
    pub fn begin_record(&mut self, opcode: u8) -> usize {
        let at = self.0.len();
        self.0.push(opcode);
        self.u64(0);
        at
    }
    /// Patches the length of the record begun at `at`.
    pub fn end_record(&mut self, at: usize) {
        let n = (self.0.len() - at - RECORD_PREFIX) as u64;
        self.0[at + 1..at + RECORD_PREFIX].copy_from_slice(&n.to_le_bytes());
    }
}

/// Reads a record body's fields; `None` past its end.
pub(crate) struct Dec<'a> {
    b: &'a [u8],
    i: usize,
}

impl<'a> Dec<'a> {
    pub fn new(b: &'a [u8]) -> Self {
        Self { b, i: 0 }
    }
    pub fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.i.checked_add(n)?;
        let s = self.b.get(self.i..end)?;
        self.i = end;
        Some(s)
    }
    pub fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes(self.take(2)?.try_into().ok()?))
    }
    pub fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    pub fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    pub fn str(&mut self) -> Option<&'a str> {
        let n = self.u32()? as usize;
        std::str::from_utf8(self.take(n)?).ok()
    }
    /// A u32-length-prefixed byte string (a map or an array, undecoded).
    pub fn prefixed(&mut self) -> Option<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    pub fn at_end(&self) -> bool {
        self.i >= self.b.len()
    }
}
