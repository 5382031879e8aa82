//! Chunk compression: whole chunks in one call (the zstd context kept between chunks), with
//! the `zstd` and `lz4` crates' safe interfaces.
//!
//! MCAP's `"zstd"` is a zstd frame and `"lz4"` an LZ4 *frame* (not a raw block), what every
//! MCAP reader decodes; `""` is no compression.

use std::io::{self, Read, Write};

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
    /// None: the messages as they are.
    None,
}

/// The zstd level used when none is given: zstd's own default, 3. On a cycle's messages side by
/// side it finds what level 1 misses (the same doubles a few hundred bytes apart): 193 against
/// 210 bytes a cycle, for 2.3 against 1.85 µs of the recorder's time (docs/benchmarks.md,
/// "Each value once, side by side").
pub const ZSTD_LEVEL: i32 = 3;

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

/// Compresses `src` into `dst` (replaced) as one LZ4 frame: 64 KiB linked blocks, no
/// checksums (the MCAP chunk has its own CRC, and some MCAP tools mishandle block checksums).
fn lz4_compress(level: i32, src: &[u8], dst: &mut Vec<u8>) -> io::Result<()> {
    use lz4::liblz4::BlockChecksum;
    use lz4::{BlockMode, BlockSize, ContentChecksum};
    dst.clear();
    let mut encoder = lz4::EncoderBuilder::new()
        .block_size(BlockSize::Max64KB)
        .block_mode(BlockMode::Linked)
        .checksum(ContentChecksum::NoChecksum)
        .block_checksum(BlockChecksum::NoBlockChecksum)
        // liblz4 reads an `int`: a negative level is its "fast acceleration".
        .level(level as u32)
        .build(std::mem::take(dst))?;
    encoder.write_all(src)?;
    let (out, result) = encoder.finish();
    *dst = out;
    result
}

/// Decompresses the LZ4 frame(s) in `src` into all of `dst`.
fn lz4_decompress(src: &[u8], dst: &mut [u8]) -> io::Result<()> {
    let mut decoder = lz4::Decoder::new(src)?;
    decoder.read_exact(dst).map_err(|e| match e.kind() {
        io::ErrorKind::UnexpectedEof => {
            io::Error::other("lz4: the chunk ends before its declared size")
        }
        _ => e,
    })
}

/// Compresses chunks, keeping its context between them.
pub(crate) struct Compressor {
    compression: Compression,
    level: i32,
    zstd: Option<zstd::bulk::Compressor<'static>>,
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
            Compression::Lz4 => lz4_compress(self.level, src, dst),
        }
    }
}

/// Decompresses chunks of any of the three kinds, keeping the zstd context between them.
#[derive(Default)]
pub(crate) struct Decompressor {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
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
                dst.resize(size, 0);
                lz4_decompress(src, dst)
            }
            other => Err(io::Error::other(format!(
                "unsupported chunk compression {other:?}"
            ))),
        }
    }
}
