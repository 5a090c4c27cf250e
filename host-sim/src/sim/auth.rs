//! The run's key: which one signs the simulator's commands and how the firmware it starts
//! gets the same one (`docs/security.md`).

use anyhow::Context;
use shared::wire::secoc::Key;
use shared_host::harness::KeyArg;

use super::options::RunKey;

/// A resolved key, and the firmware argument that hands it over.
pub(crate) struct RunAuth {
    /// The key the simulator signs with.
    pub(crate) key: Key,
    /// `--key FILE` or `--insecure-no-auth` for the firmware.
    pub(crate) arg: KeyArg,
    /// The directory of a generated key file (removed with the run).
    _dir: Option<tempfile::TempDir>,
}

impl RunAuth {
    /// Resolves `key`: a generated key goes to a private temporary directory (mode 700, the
    /// file 600) that lives as long as the run, so no secret stays behind in the output.
    ///
    /// # Errors
    /// The key file cannot be read or is not private; the random source failed.
    pub(crate) fn resolve(key: &RunKey) -> anyhow::Result<Self> {
        match key {
            RunKey::Generate => {
                let dir = tempfile::Builder::new()
                    .prefix("vf-key-")
                    .tempdir()
                    .context("creating the run's key directory")?;
                let (key, arg) = shared_host::harness::fresh_key(dir.path())?;
                Ok(Self {
                    key,
                    arg,
                    _dir: Some(dir),
                })
            }
            RunKey::File(p) => Ok(Self {
                key: shared_host::keyfile::load(p)?,
                arg: KeyArg::File(p.clone()),
                _dir: None,
            }),
            RunKey::Insecure => {
                eprintln!(
                    "host-sim: !!! INSECURE: --insecure-no-auth — commands are signed with the \
                     public all-zero key; anyone on this bus can command the firmware !!!"
                );
                Ok(Self {
                    key: Key::INSECURE_PUBLIC,
                    arg: KeyArg::InsecureNoAuth,
                    _dir: None,
                })
            }
        }
    }
}
