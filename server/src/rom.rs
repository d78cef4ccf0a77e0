//! Where `sap` finds the Super Mario Bros ROM: never shipped, given by
//! `--rom`, `$SAP_SMB_ROM`, or the one an installed gym-super-mario-bros ships.

use anyhow::{Result, bail};
use sap_envs::nes::{NesError, ROM_ENV, Rom, rom_path};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Where the Super Mario Bros ROM was looked for, in order, and where it was
/// found: `--rom`, then `$SAP_SMB_ROM`, then the ROM an installed
/// gym-super-mario-bros ships (the package's folder asked of `python3` on
/// PATH without importing it, which would take seconds).
#[derive(Debug, Clone, PartialEq)]
pub struct RomSearch {
    pub found: Option<PathBuf>,
    /// One line per place looked at, with what was there.
    pub looked: Vec<String>,
}

/// Prints where gym_super_mario_bros' ROM would be, or nothing.
const FIND_ROM: &str = "import importlib.util as u, os\n\
s = u.find_spec('gym_super_mario_bros')\n\
print(os.path.join(os.path.dirname(s.origin), '_roms', 'super-mario-bros.nes') if s else '')";

impl RomSearch {
    /// Looks for the ROM as `sap` does everywhere.
    pub fn run(flag: Option<&Path>) -> Self {
        Self::with_python(flag, "python3")
    }

    fn with_python(flag: Option<&Path>, python: &str) -> Self {
        if let Ok(p) = rom_path(flag) {
            let from = if flag.is_some() { "--rom" } else { ROM_ENV };
            return Self {
                looked: vec![format!("{from}: {}", p.display())],
                found: Some(p),
            };
        }
        let mut looked = vec![format!("--rom: not given; ${ROM_ENV}: unset")];
        let answer = Command::new(python)
            .args(["-c", FIND_ROM])
            .stderr(Stdio::null())
            .output();
        let found = match answer {
            Err(e) => {
                looked.push(format!("{python}: cannot run ({e})"));
                None
            }
            Ok(out) => {
                let path = String::from_utf8_lossy(&out.stdout).trim().to_string();
                if !out.status.success() || path.is_empty() {
                    looked.push(format!("{python}: gym_super_mario_bros is not installed"));
                    None
                } else if Path::new(&path).is_file() {
                    looked.push(format!("{python}: gym_super_mario_bros ships {path}"));
                    Some(PathBuf::from(path))
                } else {
                    looked.push(format!("{python}: gym_super_mario_bros has no {path}"));
                    None
                }
            }
        };
        Self { found, looked }
    }

    /// The ROM, or an error that says where it was looked for and how to get one.
    pub fn rom(&self) -> Result<Rom> {
        match &self.found {
            Some(p) => Ok(Rom::read(p)?),
            None => bail!(
                "{} (looked at: {})",
                NesError::NoRom,
                self.looked.join("; ")
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A stand-in `python3` that answers the search's question with `answer`.
    fn fake_python(dir: &Path, answer: &str) -> String {
        let path = dir.join("python3");
        std::fs::write(&path, format!("#!/bin/sh\necho '{answer}'\n")).expect("write");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).expect("chmod");
        path.display().to_string()
    }

    #[test]
    fn the_rom_is_found_where_gym_super_mario_bros_keeps_it_and_the_search_says_where_it_looked() {
        if std::env::var_os(ROM_ENV).is_some() {
            // $SAP_SMB_ROM comes first; the flag case below still runs.
            let flag = Path::new("/given.nes");
            assert_eq!(RomSearch::run(Some(flag)).found.as_deref(), Some(flag));
            return;
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let rom = dir.path().join("super-mario-bros.nes");
        std::fs::write(&rom, b"NES\x1a").expect("write");
        let python = fake_python(dir.path(), &rom.display().to_string());
        let found = RomSearch::with_python(None, &python);
        assert_eq!(found.found.as_deref(), Some(rom.as_path()));
        assert!(found.looked.last().expect("looked").contains("ships"));

        let python = fake_python(dir.path(), "");
        let none = RomSearch::with_python(None, &python);
        assert_eq!(none.found, None);
        let err = none.rom().expect_err("no ROM").to_string();
        assert!(
            err.contains("not installed") && err.contains("--rom"),
            "{err}"
        );

        let python = fake_python(dir.path(), "/nowhere/super-mario-bros.nes");
        assert!(RomSearch::with_python(None, &python).looked[1].contains("has no"));
        let missing = RomSearch::with_python(None, "/no/such/python3");
        assert!(
            missing.looked[1].contains("cannot run"),
            "{:?}",
            missing.looked
        );

        let flag = Path::new("/given.nes");
        let given = RomSearch::with_python(Some(flag), "/no/such/python3");
        assert_eq!(
            (given.found.as_deref(), given.looked.len()),
            (Some(flag), 1)
        );
    }
}
