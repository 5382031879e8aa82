//! The JSON fast paths of the hot messages: a writer that emits exactly the bytes serde_json
//! emits for them (same key order, `zmij` shortest round-trip floats, `itoa` integers, `null` for
//! a non-finite float, serde_json's string escapes), straight into the chunk buffer; and a
//! parser for the fields a replay reads, which gives up (and the caller falls back to
//! serde_json) on anything it does not expect, so it never returns a value serde_json would not.

/// Appends JSON fragments to a buffer.
pub(crate) struct Out<'a>(pub &'a mut Vec<u8>);

impl Out<'_> {
    /// Bytes as they are (keys and punctuation, already JSON).
    #[inline]
    pub fn raw(&mut self, s: &[u8]) -> &mut Self {
        self.0.extend_from_slice(s);
        self
    }

    #[inline]
    pub fn u64(&mut self, v: u64) -> &mut Self {
        let mut b = itoa::Buffer::new();
        self.0.extend_from_slice(b.format(v).as_bytes());
        self
    }

    #[inline]
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.u64(u64::from(v))
    }

    #[inline]
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.raw(if v { b"true" } else { b"false" })
    }

    /// A float as serde_json writes it; `null` when not finite.
    #[inline]
    pub fn f64(&mut self, v: f64) -> &mut Self {
        if v.is_finite() {
            let mut b = zmij::Buffer::new();
            self.0.extend_from_slice(b.format_finite(v).as_bytes());
        } else {
            self.0.extend_from_slice(b"null");
        }
        self
    }

    #[inline]
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        self.0.push(b'[');
        for (i, &x) in v.iter().enumerate() {
            if i > 0 {
                self.0.push(b',');
            }
            self.f64(x);
        }
        self.0.push(b']');
        self
    }

    #[inline]
    pub fn opt_u64(&mut self, v: Option<u64>) -> &mut Self {
        match v {
            Some(v) => self.u64(v),
            None => self.raw(b"null"),
        }
    }

    /// A string with serde_json's escapes: `"`, `\`, and the control characters (`\b`, `\t`,
    /// `\n`, `\f`, `\r`, else `\u00xx`); everything else as it is.
    pub fn str(&mut self, s: &str) -> &mut Self {
        const HEX: &[u8; 16] = b"0123456789abcdef";
        let bytes = s.as_bytes();
        self.0.push(b'"');
        let mut start = 0;
        for (i, &c) in bytes.iter().enumerate() {
            let esc: &[u8] = match c {
                b'"' => b"\\\"",
                b'\\' => b"\\\\",
                0x08 => b"\\b",
                0x09 => b"\\t",
                0x0a => b"\\n",
                0x0c => b"\\f",
                0x0d => b"\\r",
                0x00..=0x1f => {
                    self.0.extend_from_slice(&bytes[start..i]);
                    self.0.extend_from_slice(b"\\u00");
                    self.0.push(HEX[usize::from(c >> 4)]);
                    self.0.push(HEX[usize::from(c & 0xf)]);
                    start = i + 1;
                    continue;
                }
                _ => continue,
            };
            self.0.extend_from_slice(&bytes[start..i]);
            self.0.extend_from_slice(esc);
            start = i + 1;
        }
        self.0.extend_from_slice(&bytes[start..]);
        self.0.push(b'"');
        self
    }
}

/// A strict little JSON reader over one payload. Every method returns `None` where the input
/// is not what the fast path handles; the caller then decodes the payload with serde_json.
pub(crate) struct Parser<'a> {
    b: &'a [u8],
    i: usize,
}

impl<'a> Parser<'a> {
    pub fn new(b: &'a [u8]) -> Self {
        Self { b, i: 0 }
    }

    #[inline]
    fn ws(&mut self) {
        while let Some(&c) = self.b.get(self.i) {
            if matches!(c, b' ' | b'\n' | b'\r' | b'\t') {
                self.i += 1;
            } else {
                break;
            }
        }
    }

    #[inline]
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    #[inline]
    fn eat(&mut self, c: u8) -> Option<()> {
        self.ws();
        if self.peek()? == c {
            self.i += 1;
            Some(())
        } else {
            None
        }
    }

    /// The members of an object: `f(self, key)` reads each value. Keys with escapes are not
    /// handled.
    pub fn object(&mut self, mut f: impl FnMut(&mut Self, &'a [u8]) -> Option<()>) -> Option<()> {
        self.eat(b'{')?;
        self.ws();
        if self.peek()? == b'}' {
            self.i += 1;
            return Some(());
        }
        loop {
            self.eat(b'"')?;
            let start = self.i;
            let len = self.b[start..].iter().position(|&c| c == b'"')?;
            let key = &self.b[start..start + len];
            if key.iter().any(|&c| c == b'\\' || c < 0x20) {
                return None;
            }
            self.i = start + len + 1;
            self.eat(b':')?;
            self.ws();
            f(self, key)?;
            self.ws();
            match self.peek()? {
                b',' => self.i += 1,
                b'}' => {
                    self.i += 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    /// Exactly the bytes `s` next (a key and its punctuation, as this crate writes them).
    #[inline]
    pub fn lit(&mut self, s: &[u8]) -> Option<()> {
        if self.b.get(self.i..self.i + s.len())? == s {
            self.i += s.len();
            Some(())
        } else {
            None
        }
    }

    /// Passes over the bytes up to and including the next `c` (the end of a string or of a
    /// flat array), not looking at what is between: for fields the caller does not read.
    #[inline]
    pub fn past(&mut self, c: u8) -> Option<()> {
        let n = memchr::memchr(c, &self.b[self.i..])?;
        // An escaped quote would end a string early: not for the fast path.
        if c == b'"' && n > 0 && self.b[self.i + n - 1] == b'\\' {
            return None;
        }
        self.i += n + 1;
        Some(())
    }

    /// Passes over plain digits (an integer the caller does not read).
    #[inline]
    pub fn digits(&mut self) -> Option<()> {
        let n = self.b[self.i..]
            .iter()
            .take_while(|c| c.is_ascii_digit())
            .count();
        if n == 0 {
            return None;
        }
        self.i += n;
        Some(())
    }

    /// Nothing but whitespace left.
    pub fn end(&mut self) -> Option<()> {
        self.ws();
        (self.i == self.b.len()).then_some(())
    }

    /// An unsigned integer in its plain JSON form (no sign, fraction or exponent).
    #[inline]
    pub fn u64(&mut self) -> Option<u64> {
        let digits = self.b[self.i..]
            .iter()
            .take_while(|c| c.is_ascii_digit())
            .count();
        if digits == 0 || (digits > 1 && self.b[self.i] == b'0') {
            return None;
        }
        let end = self.i + digits;
        if matches!(self.b.get(end), Some(b'.' | b'e' | b'E' | b'-' | b'+')) {
            return None;
        }
        let mut v: u64 = 0;
        for &c in &self.b[self.i..end] {
            v = v.checked_mul(10)?.checked_add(u64::from(c - b'0'))?;
        }
        self.i = end;
        Some(v)
    }

    #[inline]
    pub fn u32(&mut self) -> Option<u32> {
        u32::try_from(self.u64()?).ok()
    }

    /// A float: a JSON number with a fraction or an exponent (what `zmij` writes), or `null`
    /// (NaN). Parsed correctly rounded, as serde_json's `float_roundtrip` does.
    #[inline]
    pub fn f64(&mut self) -> Option<f64> {
        let b = self.b;
        let start = self.i;
        let mut i = start;
        if b.get(i) == Some(&b'n') {
            if b.get(i..i + 4)? == b"null" {
                self.i = i + 4;
                return Some(f64::NAN);
            }
            return None;
        }
        if b.get(i) == Some(&b'-') {
            i += 1;
        }
        let int_start = i;
        while b.get(i).is_some_and(u8::is_ascii_digit) {
            i += 1;
        }
        let int_len = i - int_start;
        if int_len == 0 || (int_len > 1 && b[int_start] == b'0') {
            return None;
        }
        let mut float_form = false;
        if b.get(i) == Some(&b'.') {
            i += 1;
            let s = i;
            while b.get(i).is_some_and(u8::is_ascii_digit) {
                i += 1;
            }
            if i == s {
                return None;
            }
            float_form = true;
        }
        if matches!(b.get(i), Some(b'e' | b'E')) {
            i += 1;
            if matches!(b.get(i), Some(b'+' | b'-')) {
                i += 1;
            }
            let s = i;
            while b.get(i).is_some_and(u8::is_ascii_digit) {
                i += 1;
            }
            if i == s {
                return None;
            }
            float_form = true;
        }
        if !float_form {
            return None;
        }
        // SAFETY: `b[start..i]` was checked above to be ASCII (sign, digits, `.`, `e`, `E`).
        let text = unsafe { std::str::from_utf8_unchecked(&b[start..i]) };
        let v: f64 = text.parse().ok()?;
        // Out of range (serde_json refuses it) or an underflow to zero: not for the fast path.
        if !v.is_finite() || (v == 0.0 && b[start..i].iter().any(|c| (b'1'..=b'9').contains(c))) {
            // Digits after an exponent marker are not mantissa digits; decide conservatively.
            return None;
        }
        self.i = i;
        Some(v)
    }

    /// An array of exactly `N` floats (or nulls).
    #[inline]
    pub fn f64s<const N: usize>(&mut self) -> Option<[f64; N]> {
        self.eat(b'[')?;
        let mut out = [0.0; N];
        for (k, slot) in out.iter_mut().enumerate() {
            if k > 0 {
                self.eat(b',')?;
            }
            self.ws();
            *slot = self.f64()?;
        }
        self.eat(b']')?;
        Some(out)
    }

    /// Passes over one value of the simple kinds our messages have (numbers, `null`, `true`,
    /// `false`, strings, arrays of those); anything else gives up.
    pub fn skip(&mut self) -> Option<()> {
        self.ws();
        match self.peek()? {
            b'"' => {
                self.i += 1;
                loop {
                    match *self.b.get(self.i)? {
                        b'"' => {
                            self.i += 1;
                            return Some(());
                        }
                        b'\\' => self.i += 2,
                        c if c < 0x20 => return None,
                        _ => self.i += 1,
                    }
                }
            }
            b'[' => {
                self.i += 1;
                self.ws();
                if self.peek()? == b']' {
                    self.i += 1;
                    return Some(());
                }
                loop {
                    match self.peek()? {
                        b'[' | b'{' => return None,
                        _ => self.skip()?,
                    }
                    self.ws();
                    match self.peek()? {
                        b',' => self.i += 1,
                        b']' => {
                            self.i += 1;
                            return Some(());
                        }
                        _ => return None,
                    }
                    self.ws();
                }
            }
            b'n' => self.literal(b"null"),
            b't' => self.literal(b"true"),
            b'f' => self.literal(b"false"),
            b'-' | b'0'..=b'9' => {
                let n = self.b[self.i..]
                    .iter()
                    .take_while(|c| matches!(c, b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E'))
                    .count();
                self.i += n;
                Some(())
            }
            _ => None,
        }
    }

    fn literal(&mut self, word: &[u8]) -> Option<()> {
        if self.b.get(self.i..self.i + word.len())? == word {
            self.i += word.len();
            Some(())
        } else {
            None
        }
    }
}

/// Which of up to 64 fields were seen: a second sighting (serde_json refuses duplicate fields)
/// gives up.
#[derive(Default)]
pub(crate) struct Seen(u64);

impl Seen {
    #[inline]
    pub fn mark(&mut self, bit: u32) -> Option<()> {
        let m = 1u64 << bit;
        if self.0 & m != 0 {
            return None;
        }
        self.0 |= m;
        Some(())
    }

    /// All of the first `n` fields were seen.
    #[inline]
    pub fn all(&self, n: u32) -> bool {
        self.0 == (1u64 << n) - 1
    }
}
