//! The key file of the authenticated frames (`docs/security.md`).
//!
//! One line of 32 hexadecimal digits (the 16 key bytes), optionally followed by a newline.
//! A key file must be readable by its owner only: [`load`] refuses one that grants any
//! permission to the group or to others (`chmod 600`), as OpenSSH does for private keys —
//! a key others can read authenticates them too.

use std::fmt;
use std::fs;
use std::io::{self, Write};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use shared::wire::secoc::{KEY_LEN, Key};

/// Why a key file could not be used.
#[derive(Debug)]
pub enum KeyFileError {
    /// Reading or writing the file failed.
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// The file grants permissions to group or others.
    Permissions {
        /// The file.
        path: PathBuf,
        /// Its mode bits.
        mode: u32,
    },
    /// The content is not 32 hexadecimal digits.
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: &'static str,
    },
    /// The key is all `0xFF` (erased flash: not a key).
    Unprovisioned {
        /// The file.
        path: PathBuf,
    },
    /// The operating system's random source failed.
    Random(getrandom::Error),
}

impl fmt::Display for KeyFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KeyFileError::Io { path, source } => write!(f, "key file {}: {source}", path.display()),
            KeyFileError::Permissions { path, mode } => write!(
                f,
                "key file {} is accessible by group or others (mode {:03o}); run `chmod 600 {}`",
                path.display(),
                mode & 0o777,
                path.display()
            ),
            KeyFileError::Format { path, what } => write!(
                f,
                "key file {}: {what} (expected one line of 32 hexadecimal digits)",
                path.display()
            ),
            KeyFileError::Unprovisioned { path } => {
                write!(f, "key file {}: all 0xFF is not a key", path.display())
            }
            KeyFileError::Random(e) => write!(f, "the system random source failed: {e}"),
        }
    }
}

impl std::error::Error for KeyFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            KeyFileError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Parses the content of a key file.
///
/// # Errors
/// [`KeyFileError::Format`] or [`KeyFileError::Unprovisioned`] (with `path` for the message).
pub fn parse(text: &str, path: &Path) -> Result<Key, KeyFileError> {
    let fmt = |what| KeyFileError::Format {
        path: path.to_path_buf(),
        what,
    };
    let line = text.strip_suffix('\n').unwrap_or(text);
    if line.len() != 2 * KEY_LEN {
        return Err(fmt("wrong length"));
    }
    if !line.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(fmt("not hexadecimal"));
    }
    let mut bytes = [0u8; KEY_LEN];
    for (i, b) in bytes.iter_mut().enumerate() {
        let pair = line.get(2 * i..2 * i + 2).ok_or(fmt("wrong length"))?;
        *b = u8::from_str_radix(pair, 16).map_err(|_| fmt("not hexadecimal"))?;
    }
    Key::new(bytes).ok_or(KeyFileError::Unprovisioned {
        path: path.to_path_buf(),
    })
}

/// Reads the key file at `path`.
///
/// # Errors
/// [`KeyFileError`]: unreadable, accessible by group or others, or malformed.
pub fn load(path: &Path) -> Result<Key, KeyFileError> {
    let io = |source| KeyFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = fs::metadata(path).map_err(io)?;
    let mode = meta.permissions().mode();
    if mode & 0o077 != 0 {
        return Err(KeyFileError::Permissions {
            path: path.to_path_buf(),
            mode,
        });
    }
    let text = fs::read_to_string(path).map_err(io)?;
    parse(&text, path)
}

/// Writes `key` to a new file at `path`, created with mode 600 (an existing file is
/// refused, so a key is never overwritten by accident).
///
/// # Errors
/// [`KeyFileError::Io`].
pub fn write(path: &Path, key: &Key) -> Result<(), KeyFileError> {
    let io = |source| KeyFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(io)?;
    let hex: String = key.bytes().iter().map(|b| format!("{b:02x}")).collect();
    writeln!(f, "{hex}").map_err(io)?;
    f.sync_all().map_err(io)
}

/// A fresh random key from the operating system's CSPRNG.
///
/// # Errors
/// [`KeyFileError::Random`].
pub fn generate() -> Result<Key, KeyFileError> {
    loop {
        let mut bytes = [0u8; KEY_LEN];
        getrandom::fill(&mut bytes).map_err(KeyFileError::Random)?;
        // All 0xFF (2⁻¹²⁸) or all zero (the public insecure key) would not be a secret.
        if let Some(k) = Key::new(bytes).filter(|k| !k.is_insecure()) {
            return Ok(k);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_load_round_trip_and_refusals() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("vf.key");
        let k = generate().unwrap();
        write(&p, &k).unwrap();
        assert_eq!(load(&p).unwrap(), k);
        assert_eq!(
            fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
        // Never overwritten.
        assert!(matches!(write(&p, &k), Err(KeyFileError::Io { .. })));
        fs::set_permissions(&p, fs::Permissions::from_mode(0o644)).unwrap();
        let e = load(&p).unwrap_err();
        assert!(matches!(e, KeyFileError::Permissions { .. }));
        assert!(e.to_string().contains("chmod 600"), "{e}");
        let missing = load(&dir.path().join("nope")).unwrap_err();
        assert!(matches!(missing, KeyFileError::Io { .. }));
    }

    #[test]
    fn malformed_content_is_a_typed_error() {
        let p = Path::new("k");
        let ok = "000102030405060708090a0b0c0d0e0f";
        assert!(parse(ok, p).is_ok());
        assert!(parse(&format!("{ok}\n"), p).is_ok());
        for bad in [
            "",
            "00",
            &format!("{ok}00"),
            "zz0102030405060708090a0b0c0d0e0f",
        ] {
            assert!(
                matches!(parse(bad, p), Err(KeyFileError::Format { .. })),
                "{bad}"
            );
        }
        assert!(matches!(
            parse(&"f".repeat(32), p),
            Err(KeyFileError::Unprovisioned { .. })
        ));
    }
}
