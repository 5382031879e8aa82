//! Which controller may drive the arm: the run key that binds a plant to the controllers it
//! was started with.
//!
//! A [`RunKey`] is 128 random bits kept in an owner-only file (one line of 32 hex digits). A
//! plant started with it reads commands only from *keyed* boards,
//! `torqueloop/<instance>/command/<source>/<tag>`, whose tag is derived from the key
//! ([`RunKey::board_tag`]): a process that was not given the key — a controller left over from
//! an earlier run, a client written from docs/protocol.md, a second tool started by mistake —
//! writes the plain `command/<source>` board, which such a plant never reads. Each controller
//! start gets a board of its own (`index`), with a single writer entry: once a controller took
//! it nobody else can write it, not even after that controller was killed (iceoryx2 0.10 keeps
//! a killed writer's entry), so a restart cannot be raced and never runs out of writer
//! generations. The plant also checks the process behind each board's writer
//! (`torqueloop_plant::trust`). The key also authenticates the instance owner's handover
//! requests ([`RunKey::owner_token`]).
//!
//! The derivations are SHA-256, so a client in another language computes the same names
//! (docs/protocol.md):
//!
//! * tag = the first 16 hex digits of SHA-256(`"torqueloop-board:" ‖ key_hex ‖ ":" ‖ source ‖
//!   ":" ‖ index`), with `source` and `index` in decimal;
//! * owner token = the first 16 bytes of SHA-256(`"torqueloop-owner:" ‖ key_hex`).
//!
//! ```
//! use torqueloop_proto::bind::RunKey;
//! let key = RunKey::from_hex("000102030405060708090a0b0c0d0e0f").unwrap();
//! assert_eq!(key.board_tag(1, 0).len(), 16);
//! assert_ne!(key.board_tag(1, 0), key.board_tag(1, 1));
//! assert_eq!(key.hex(), "000102030405060708090a0b0c0d0e0f");
//! ```

use sha2::{Digest, Sha256};
use std::io::{Read as _, Write as _};
use std::os::unix::fs::{MetadataExt as _, OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

/// Bytes of a run key.
pub const KEY_BYTES: usize = 16;

/// Why a key file could not be made or used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// Reading or writing the file failed.
    #[error("key file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The file does not hold one line of 32 hex digits.
    #[error("key file {path} does not hold a run key (one line of 32 hex digits, as `torqueloop run` writes it); write one with `head -c16 /dev/urandom | xxd -p > {path}` and `chmod 600 {path}`")]
    Malformed {
        /// The file.
        path: PathBuf,
    },
    /// Another user owns the file, or others may read or write it.
    #[error("key file {path} is {why}: a run key must be owned by you and readable by nobody else (chmod 600 {path})")]
    Exposed {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
}

/// The secret that binds a plant to its controllers (see the module doc).
#[derive(Clone, PartialEq, Eq)]
pub struct RunKey([u8; KEY_BYTES]);

impl core::fmt::Debug for RunKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        // Never print the secret itself.
        f.write_str("RunKey(..)")
    }
}

fn sha256(parts: &[&[u8]]) -> [u8; 32] {
    let mut h = Sha256::new();
    for p in parts {
        h.update(p);
    }
    h.finalize().into()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl RunKey {
    /// A new key from the kernel's random source.
    pub fn generate() -> std::io::Result<Self> {
        let mut bytes = [0u8; KEY_BYTES];
        std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
        Ok(Self(bytes))
    }

    /// The key written as 32 hex digits.
    pub fn from_hex(text: &str) -> Option<Self> {
        let text = text.trim();
        if text.len() != 2 * KEY_BYTES || !text.is_ascii() {
            return None;
        }
        let mut bytes = [0u8; KEY_BYTES];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
        }
        Some(Self(bytes))
    }

    /// The key as 32 lowercase hex digits (what the file holds).
    pub fn hex(&self) -> String {
        hex(&self.0)
    }

    /// The tag of the board that controller start `index` of `source` writes (16 hex digits).
    pub fn board_tag(&self, source: u32, index: u32) -> String {
        let d = sha256(&[
            b"torqueloop-board:",
            self.hex().as_bytes(),
            format!(":{source}:{index}").as_bytes(),
        ]);
        hex(&d[..8])
    }

    /// What a handover request carries to show it comes from the instance owner.
    pub fn owner_token(&self) -> [u8; 16] {
        let d = sha256(&[b"torqueloop-owner:", self.hex().as_bytes()]);
        let mut t = [0u8; 16];
        t.copy_from_slice(&d[..16]);
        t
    }

    /// Writes a new key file at `path` (mode 0600 whatever the umask; refuses to replace a file).
    pub fn write_new(&self, path: &Path) -> Result<(), KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_owned(),
            source,
        };
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)
            .map_err(io)?;
        f.set_permissions(std::fs::Permissions::from_mode(0o600))
            .map_err(io)?;
        f.write_all(format!("{}\n", self.hex()).as_bytes())
            .map_err(io)?;
        f.sync_all().map_err(io)
    }

    /// Reads the key file at `path`: it must be a regular file of ours that nobody else may
    /// read or write.
    pub fn read(path: &Path) -> Result<Self, KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_owned(),
            source,
        };
        let meta = std::fs::symlink_metadata(path).map_err(io)?;
        // SAFETY: getuid has no preconditions and cannot fail.
        let uid = unsafe { libc::getuid() };
        let exposed = |why: String| KeyError::Exposed {
            path: path.to_owned(),
            why,
        };
        if !meta.file_type().is_file() {
            return Err(exposed("not a regular file".into()));
        }
        if meta.uid() != uid {
            return Err(exposed(format!(
                "owned by uid {}, not by you (uid {uid})",
                meta.uid()
            )));
        }
        if meta.mode() & 0o077 != 0 {
            return Err(exposed(format!("mode {:04o}", meta.mode() & 0o7777)));
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        Self::from_hex(&text).ok_or_else(|| KeyError::Malformed {
            path: path.to_owned(),
        })
    }
}

/// `torqueloop/<instance>/command/<source>/<tag>`: a keyed command board.
pub fn keyed_command_board_name(instance: &str, source: u32, tag: &str) -> String {
    format!("{}/{tag}", crate::services::command(instance, source))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags_and_tokens_are_the_documented_sha256_derivations() {
        let key = RunKey::from_hex("000102030405060708090a0b0c0d0e0f").unwrap();
        // Computed by another implementation (Python's hashlib), as docs/protocol.md tells a
        // client to:
        //   sha256(b"torqueloop-board:000102030405060708090a0b0c0d0e0f:1:0").hexdigest()[:16]
        //   sha256(b"torqueloop-owner:000102030405060708090a0b0c0d0e0f").hexdigest()[:32]
        assert_eq!(key.board_tag(1, 0), "e76fffa6820f944d");
        assert_ne!(key.board_tag(1, 0), key.board_tag(2, 0));
        assert_ne!(key.board_tag(1, 0), key.board_tag(1, 1));
        assert_eq!(hex(&key.owner_token()), "72d4e855749b9d601d8a631a0eed6047");
        assert!(
            !format!("{key:?}").contains("0001"),
            "the secret is never printed"
        );
    }

    #[test]
    fn a_key_file_is_owner_only_and_a_malformed_or_exposed_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("tl-key-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("k");
        let key = RunKey::generate().unwrap();
        key.write_new(&path).unwrap();
        let mode = std::fs::metadata(&path).unwrap().mode() & 0o777;
        assert_eq!(mode, 0o600);
        assert_eq!(RunKey::read(&path).unwrap(), key);
        assert!(
            key.write_new(&path).is_err(),
            "an existing file is never replaced"
        );
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = RunKey::read(&path).unwrap_err().to_string();
        assert!(e.contains("mode 0644") && e.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::write(&path, "not a key\n").unwrap();
        let e = RunKey::read(&path).unwrap_err().to_string();
        assert!(e.contains("32 hex digits"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
