//! The boot counter a node announces in its Status: a peer that sees it change knows the node
//! restarted (and lost its configuration), even if it missed the restart itself.

use std::fs;
use std::io::Write;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, bail};

/// The counter of this start. With `file`: the number stored there plus one, written back
/// (via a temporary file, fsync, rename) before the node joins the bus; a missing file
/// starts at 1, an unreadable one is an error (the counter must not go back). Without: the
/// wall clock in milliseconds, truncated to 32 bits (new on every start more than 1 ms
/// apart, but not persistent).
///
/// # Errors
/// The file cannot be read, does not hold a number, or cannot be written.
pub fn next(file: Option<&Path>) -> anyhow::Result<u32> {
    let Some(path) = file else {
        let ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_millis())
            .unwrap_or(1);
        return Ok((ms as u32).max(1));
    };
    let last = match fs::read_to_string(path) {
        Ok(text) => text
            .trim()
            .parse::<u32>()
            .with_context(|| format!("boot counter file {}: not a number", path.display()))?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => 0,
        Err(e) => {
            return Err(e).with_context(|| format!("reading boot counter {}", path.display()));
        }
    };
    let Some(boot) = last.checked_add(1) else {
        bail!("boot counter {} is exhausted", path.display());
    };
    let tmp = path.with_extension("tmp");
    let mut f = fs::File::create(&tmp).with_context(|| format!("writing {}", tmp.display()))?;
    writeln!(f, "{boot}").and_then(|()| f.sync_all())?;
    fs::rename(&tmp, path).with_context(|| format!("replacing {}", path.display()))?;
    Ok(boot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counter_increases_and_persists() {
        let dir = std::env::temp_dir().join(format!("vf-boot-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("boot");
        let _ = fs::remove_file(&p);
        assert_eq!(next(Some(&p)).unwrap(), 1);
        assert_eq!(next(Some(&p)).unwrap(), 2);
        assert_eq!(fs::read_to_string(&p).unwrap().trim(), "2");
        fs::write(&p, "garbage").unwrap();
        assert!(next(Some(&p)).is_err());
        assert_eq!(fs::read_to_string(&p).unwrap(), "garbage", "nothing lost");
        fs::remove_dir_all(&dir).unwrap();
    }
}
