//! Chunk compression: whole chunks in one call, with contexts kept between chunks.
//!
//! MCAP's `"zstd"` is a zstd frame and `"lz4"` an LZ4 *frame* (not a raw block), what every
//! MCAP reader decodes; `""` is no compression.

use std::io;
use std::ptr;

use lz4::liblz4::{
    BlockChecksum, BlockMode, BlockSize, ContentChecksum, FrameType, LZ4FCompressionContext,
    LZ4FDecompressionContext, LZ4FFrameInfo, LZ4FPreferences, LZ4F_VERSION,
};

/// How a recording's chunks are compressed (`record.compression`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Compression {
    /// zstd, the default (level [`ZSTD_LEVEL`] unless
    /// [`RecordOptions::level`](crate::RecordOptions::level) says otherwise): about 40 % fewer
    /// bytes than lz4 for ~20 % more writing and half lz4's decompression speed.
    #[default]
    Zstd,
    /// LZ4 frames: the cheapest to write and the fastest to decompress.
    Lz4,
    /// None: the JSON as it is, about 4–6× the bytes.
    None,
}

/// The zstd level used when none is given. Level 1 compresses these JSON chunks both faster
/// and smaller than zstd's default level 3 (see docs/benchmarks.md).
pub const ZSTD_LEVEL: i32 = 1;

impl Compression {
    /// The chunk record's `compression` field.
    pub fn mcap_name(self) -> &'static str {
        match self {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "",
        }
    }

    /// `zstd`, `lz4` or `none` (the config's spelling).
    pub fn name(self) -> &'static str {
        match self {
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
            Compression::None => "none",
        }
    }
}

fn lz4_error(code: usize) -> Option<io::Error> {
    // SAFETY: LZ4F_isError only inspects the value.
    if unsafe { lz4::liblz4::LZ4F_isError(code) } == 0 {
        None
    } else {
        Some(io::Error::other(format!("lz4 error {}", code as isize)))
    }
}

fn lz4_preferences(level: i32) -> LZ4FPreferences {
    LZ4FPreferences {
        frame_info: LZ4FFrameInfo {
            block_size_id: BlockSize::Max64KB,
            block_mode: BlockMode::Linked,
            content_checksum_flag: ContentChecksum::NoChecksum,
            frame_type: FrameType::Frame,
            content_size: 0,
            dict_id: 0,
            // The MCAP chunk has its own CRC (and some MCAP tools mishandle block checksums).
            block_checksum_flag: BlockChecksum::NoBlockChecksum,
        },
        // liblz4 reads an `int`: a negative level is its "fast acceleration".
        compression_level: level as u32,
        auto_flush: 0,
        favor_dec_speed: 0,
        reserved: [0; 3],
    }
}

/// An LZ4 frame compression context, kept between chunks.
struct Lz4Compressor(LZ4FCompressionContext);

impl Lz4Compressor {
    fn new() -> io::Result<Self> {
        let mut ctx = LZ4FCompressionContext(ptr::null_mut());
        // SAFETY: `ctx` is a valid out-pointer; the version is the one the bindings were made for.
        let code = unsafe { lz4::liblz4::LZ4F_createCompressionContext(&mut ctx, LZ4F_VERSION) };
        if let Some(e) = lz4_error(code) {
            return Err(e);
        }
        Ok(Self(ctx))
    }

    /// Compresses `src` into `dst` (cleared first) as one frame.
    fn compress(&mut self, level: i32, src: &[u8], dst: &mut Vec<u8>) -> io::Result<()> {
        let prefs = lz4_preferences(level);
        // SAFETY: pure function of its arguments; `prefs` lives across the call.
        let bound = unsafe { lz4::liblz4::LZ4F_compressBound(src.len(), &prefs) };
        // The frame header is at most 19 bytes; the bound covers the blocks and the end mark.
        let cap = bound + 64;
        dst.clear();
        dst.reserve(cap);
        let base = dst.as_mut_ptr();
        // SAFETY: `base` points to at least `cap` writable bytes (reserved above); each call
        // writes at most the capacity it is given, which stays within `cap`; `src` is valid for
        // `src.len()` bytes; the context was created by `new` and is used by this thread only.
        let written = unsafe {
            let mut n = lz4::liblz4::LZ4F_compressBegin(self.0, base, cap, &prefs);
            if let Some(e) = lz4_error(n) {
                return Err(e);
            }
            let m = lz4::liblz4::LZ4F_compressUpdate(
                self.0,
                base.add(n),
                cap - n,
                src.as_ptr(),
                src.len(),
                ptr::null(),
            );
            if let Some(e) = lz4_error(m) {
                return Err(e);
            }
            n += m;
            let m = lz4::liblz4::LZ4F_compressEnd(self.0, base.add(n), cap - n, ptr::null());
            if let Some(e) = lz4_error(m) {
                return Err(e);
            }
            n + m
        };
        // SAFETY: liblz4 initialised the first `written` bytes (≤ cap).
        unsafe { dst.set_len(written) };
        Ok(())
    }
}

impl Drop for Lz4Compressor {
    fn drop(&mut self) {
        // SAFETY: the context was created by `new` and is freed once.
        unsafe { lz4::liblz4::LZ4F_freeCompressionContext(self.0) };
    }
}

// SAFETY: the context is owned by this value alone and liblz4 contexts may move between threads
// (they are only not to be used by two at once, which `&mut self` rules out).
unsafe impl Send for Lz4Compressor {}

/// An LZ4 frame decompression context, kept between chunks.
struct Lz4Decompressor(LZ4FDecompressionContext);

impl Lz4Decompressor {
    fn new() -> io::Result<Self> {
        let mut ctx = LZ4FDecompressionContext(ptr::null_mut());
        // SAFETY: `ctx` is a valid out-pointer.
        let code = unsafe { lz4::liblz4::LZ4F_createDecompressionContext(&mut ctx, LZ4F_VERSION) };
        if let Some(e) = lz4_error(code) {
            return Err(e);
        }
        Ok(Self(ctx))
    }

    /// Decompresses the frame(s) in `src` into all of `dst`.
    fn decompress(&mut self, src: &[u8], dst: &mut [u8]) -> io::Result<()> {
        let (mut i, mut o) = (0usize, 0usize);
        let result = loop {
            if o == dst.len() {
                break Ok(());
            }
            let mut dst_size = dst.len() - o;
            let mut src_size = src.len() - i;
            // SAFETY: the pointers are valid for the sizes given (sub-slices of `dst` and
            // `src`); liblz4 writes at most `dst_size` and reads at most `src_size` bytes and
            // reports both back.
            let code = unsafe {
                lz4::liblz4::LZ4F_decompress(
                    self.0,
                    dst.as_mut_ptr().add(o),
                    &mut dst_size,
                    src.as_ptr().add(i),
                    &mut src_size,
                    ptr::null(),
                )
            };
            if let Some(e) = lz4_error(code) {
                break Err(e);
            }
            if dst_size == 0 && src_size == 0 {
                break Err(io::Error::other(
                    "lz4: the chunk ends before its declared size",
                ));
            }
            i += src_size;
            o += dst_size;
        };
        // SAFETY: the context is valid; resetting it readies it for the next frame.
        unsafe { lz4::liblz4::LZ4F_resetDecompressionContext(self.0) };
        result
    }
}

impl Drop for Lz4Decompressor {
    fn drop(&mut self) {
        // SAFETY: the context was created by `new` and is freed once.
        unsafe { lz4::liblz4::LZ4F_freeDecompressionContext(self.0) };
    }
}

// SAFETY: as for `Lz4Compressor`.
unsafe impl Send for Lz4Decompressor {}

/// Compresses chunks, keeping its context between them.
pub(crate) struct Compressor {
    compression: Compression,
    level: i32,
    zstd: Option<zstd::bulk::Compressor<'static>>,
    lz4: Option<Lz4Compressor>,
}

impl Compressor {
    pub fn new(compression: Compression, level: Option<i32>) -> Self {
        let level = level.unwrap_or(match compression {
            Compression::Zstd => ZSTD_LEVEL,
            _ => 0,
        });
        Self {
            compression,
            level,
            zstd: None,
            lz4: None,
        }
    }

    pub fn compression(&self) -> Compression {
        self.compression
    }

    /// `src` compressed into `dst`; `None` compression leaves `dst` empty (write `src`).
    pub fn compress(&mut self, src: &[u8], dst: &mut Vec<u8>) -> io::Result<()> {
        dst.clear();
        match self.compression {
            Compression::None => Ok(()),
            Compression::Zstd => {
                let c = match &mut self.zstd {
                    Some(c) => c,
                    None => self.zstd.insert(zstd::bulk::Compressor::new(self.level)?),
                };
                dst.reserve(zstd::zstd_safe::compress_bound(src.len()));
                c.compress_to_buffer(src, dst)?;
                Ok(())
            }
            Compression::Lz4 => {
                let c = match &mut self.lz4 {
                    Some(c) => c,
                    None => self.lz4.insert(Lz4Compressor::new()?),
                };
                c.compress(self.level, src, dst)
            }
        }
    }
}

/// Decompresses chunks of any of the three kinds, keeping contexts between them.
#[derive(Default)]
pub(crate) struct Decompressor {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    lz4: Option<Lz4Decompressor>,
}

impl Decompressor {
    /// Decompresses `src` (a chunk's records, compressed as `name` says) into `dst`, which is
    /// made `size` bytes long.
    pub fn decompress(
        &mut self,
        name: &str,
        src: &[u8],
        size: usize,
        dst: &mut Vec<u8>,
    ) -> io::Result<()> {
        dst.clear();
        match name {
            "zstd" => {
                let d = match &mut self.zstd {
                    Some(d) => d,
                    None => self.zstd.insert(zstd::bulk::Decompressor::new()?),
                };
                dst.reserve(size);
                let n = d.decompress_to_buffer(src, dst)?;
                if n != size {
                    return Err(io::Error::other(format!(
                        "zstd chunk: {n} bytes, the header says {size}"
                    )));
                }
                Ok(())
            }
            "lz4" => {
                let d = match &mut self.lz4 {
                    Some(d) => d,
                    None => self.lz4.insert(Lz4Decompressor::new()?),
                };
                dst.resize(size, 0);
                d.decompress(src, dst)
            }
            other => Err(io::Error::other(format!(
                "unsupported chunk compression {other:?}"
            ))),
        }
    }
}
