//! Finding the shipped files (the person weights, the demo frames) wherever the program runs:
//! in a checkout, installed with `cargo install`, copied to another machine, or inside the
//! Python wheel.
//!
//! The rule, first match wins:
//!
//! 1. the explicit path (`--weights FILE`, `Detector(weights=...)`), used as given;
//! 2. the environment variable ([`ENV_WEIGHTS`] for the weights), used as given when set and
//!    not empty;
//! 3. beside the executable: `<exe dir>/person.safetensors`, `<exe dir>/weights/person.safetensors`
//!    and `<exe dir>/../share/gated-ssd/person.safetensors` (the last one is where an
//!    installation under a prefix puts data: `<prefix>/bin/gated-ssd` and
//!    `<prefix>/share/gated-ssd/`);
//! 4. the data folders the caller gives, in order (the Python package passes its own), as
//!    `<data dir>/person.safetensors`;
//! 5. the checkout the program was built from (`weights/person.safetensors` under the crate's
//!    folder at build time), which a `cargo install --path .` binary still finds while that
//!    checkout exists.
//!
//! An explicit path or the environment variable is never searched past: a missing file there
//! is the loader's error, naming that file. When no place holds the file,
//! [`Error::NotFound`] lists every place tried.
//!
//! ```no_run
//! let weights = gated_ssd::locate::weights(None, &[])?;
//! println!("using {}", weights.display());
//! # Ok::<(), gated_ssd::Error>(())
//! ```

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Environment variable naming the weights file to use when no explicit path is given.
pub const ENV_WEIGHTS: &str = "GATED_SSD_WEIGHTS";

/// File name of the shipped person weights.
pub const WEIGHTS_FILE: &str = "person.safetensors";

/// The checkout this crate was built from (its `Cargo.toml` folder at build time).
pub const CHECKOUT: &str = env!("CARGO_MANIFEST_DIR");

/// A file or folder that ships with the detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Asset {
    /// `person.safetensors`, the trained person detector.
    Weights,
    /// The six demo frames (`examples/six_cam/frames` in the checkout).
    DemoFrames,
}

impl Asset {
    /// What the asset is, in words (for error messages).
    pub fn describe(self) -> &'static str {
        match self {
            Asset::Weights => "person weights (person.safetensors)",
            Asset::DemoFrames => "demo frames folder",
        }
    }

    /// The environment variable that names it, if any.
    pub fn env_var(self) -> Option<&'static str> {
        match self {
            Asset::Weights => Some(ENV_WEIGHTS),
            Asset::DemoFrames => None,
        }
    }

    /// Its path relative to an installed data folder (`share/gated-ssd/`, a wheel's data).
    fn data_name(self) -> &'static str {
        match self {
            Asset::Weights => WEIGHTS_FILE,
            Asset::DemoFrames => "frames",
        }
    }

    /// Its path relative to the checkout.
    fn checkout_name(self) -> &'static str {
        match self {
            Asset::Weights => "weights/person.safetensors",
            Asset::DemoFrames => "examples/six_cam/frames",
        }
    }

    fn present(self, p: &Path) -> bool {
        match self {
            Asset::Weights => p.is_file(),
            Asset::DemoFrames => p.is_dir(),
        }
    }
}

/// One place the search looks, and why it looks there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place {
    /// Which rule produced it ("beside the executable", "data folder", "checkout").
    pub rule: &'static str,
    /// The file or folder looked for there.
    pub path: PathBuf,
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.path.display(), self.rule)
    }
}

/// The weights to use: `explicit`, else [`ENV_WEIGHTS`], else the first of
/// [`candidates`]`(Asset::Weights, data_dirs)` that exists (see the module docs).
pub fn weights(explicit: Option<&Path>, data_dirs: &[PathBuf]) -> Result<PathBuf> {
    find(Asset::Weights, explicit, data_dirs)
}

/// The demo frames folder: `explicit`, else the first of
/// [`candidates`]`(Asset::DemoFrames, data_dirs)` that exists.
pub fn demo_frames(explicit: Option<&Path>, data_dirs: &[PathBuf]) -> Result<PathBuf> {
    find(Asset::DemoFrames, explicit, data_dirs)
}

/// `asset` by the module's rule, with the environment and executable of this process.
pub fn find(asset: Asset, explicit: Option<&Path>, data_dirs: &[PathBuf]) -> Result<PathBuf> {
    let env = asset.env_var().and_then(std::env::var_os);
    let exe_dir = exe_dir();
    search(asset, explicit, env, exe_dir.as_deref(), data_dirs, Path::new(CHECKOUT))
}

/// The places searched after the explicit path and the environment, in order, for this
/// process's executable.
pub fn candidates(asset: Asset, data_dirs: &[PathBuf]) -> Vec<Place> {
    places(asset, exe_dir().as_deref(), data_dirs, Path::new(CHECKOUT))
}

fn exe_dir() -> Option<PathBuf> {
    std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf))
}

fn places(asset: Asset, exe_dir: Option<&Path>, data_dirs: &[PathBuf], checkout: &Path) -> Vec<Place> {
    let mut v = Vec::new();
    if let Some(d) = exe_dir {
        let name = asset.data_name();
        let rule = "beside the executable";
        v.push(Place { rule, path: d.join(name) });
        if asset == Asset::Weights {
            v.push(Place { rule, path: d.join("weights").join(name) });
        }
        v.push(Place { rule, path: d.join("..").join("share").join("gated-ssd").join(name) });
    }
    for d in data_dirs {
        v.push(Place { rule: "data folder", path: d.join(asset.data_name()) });
    }
    v.push(Place { rule: "checkout", path: checkout.join(asset.checkout_name()) });
    v
}

/// The rule itself, with everything it reads from the process passed in (so tests need not
/// change the environment).
fn search(
    asset: Asset,
    explicit: Option<&Path>,
    env: Option<OsString>,
    exe_dir: Option<&Path>,
    data_dirs: &[PathBuf],
    checkout: &Path,
) -> Result<PathBuf> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    if let Some(v) = env.filter(|v| !v.is_empty() && asset.env_var().is_some()) {
        return Ok(PathBuf::from(v));
    }
    let tried = places(asset, exe_dir, data_dirs, checkout);
    match tried.iter().find(|p| asset.present(&p.path)) {
        Some(p) => Ok(p.path.clone()),
        None => Err(Error::NotFound { what: asset.describe(), env: asset.env_var(), tried }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gated-ssd-locate-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    #[test]
    fn explicit_and_environment_are_used_as_given() {
        let d = scratch("explicit");
        let missing = d.join("nowhere.safetensors");
        let got = search(Asset::Weights, Some(&missing), Some("env".into()), Some(&d), &[], &d).unwrap();
        assert_eq!(got, missing, "explicit wins even when it does not exist");
        let got = search(Asset::Weights, None, Some("/from/env.safetensors".into()), Some(&d), &[], &d).unwrap();
        assert_eq!(got, PathBuf::from("/from/env.safetensors"));
        // An empty variable counts as unset.
        let err = search(Asset::Weights, None, Some("".into()), None, &[], &d).unwrap_err();
        assert!(matches!(err, Error::NotFound { .. }), "{err}");
    }

    #[test]
    fn order_is_exe_then_share_then_data_then_checkout() {
        let d = scratch("order");
        let (bin, data, checkout) = (d.join("prefix/bin"), d.join("wheel"), d.join("checkout"));
        std::fs::create_dir_all(&bin).unwrap();
        let find = || search(Asset::Weights, None, None, Some(&bin), std::slice::from_ref(&data), &checkout).unwrap();
        touch(&checkout.join("weights/person.safetensors"));
        assert_eq!(find(), checkout.join("weights/person.safetensors"));
        touch(&data.join(WEIGHTS_FILE));
        assert_eq!(find(), data.join(WEIGHTS_FILE));
        let share = bin.join("../share/gated-ssd").join(WEIGHTS_FILE);
        touch(&share);
        assert_eq!(find(), share);
        touch(&bin.join("weights").join(WEIGHTS_FILE));
        assert_eq!(find(), bin.join("weights").join(WEIGHTS_FILE));
        touch(&bin.join(WEIGHTS_FILE));
        assert_eq!(find(), bin.join(WEIGHTS_FILE));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn not_found_names_every_place_tried() {
        let d = scratch("none");
        let (bin, data, checkout) = (d.join("bin"), d.join("data"), d.join("checkout"));
        let err = search(Asset::Weights, None, None, Some(&bin), std::slice::from_ref(&data), &checkout).unwrap_err();
        let text = err.to_string();
        let want = places(Asset::Weights, Some(&bin), &[data], &checkout);
        assert_eq!(want.len(), 5);
        for p in &want {
            assert!(text.contains(&p.path.display().to_string()), "{text} lacks {p}");
        }
        assert!(text.contains(ENV_WEIGHTS), "{text}");
        // A folder named like the weights file is not the weights.
        std::fs::create_dir_all(checkout.join("weights/person.safetensors")).unwrap();
        assert!(search(Asset::Weights, None, None, None, &[], &checkout).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn demo_frames_are_a_folder() {
        let d = scratch("frames");
        let checkout = d.join("checkout");
        let frames = checkout.join("examples/six_cam/frames");
        assert!(search(Asset::DemoFrames, None, Some("ignored".into()), None, &[], &checkout).is_err());
        std::fs::create_dir_all(&frames).unwrap();
        assert_eq!(search(Asset::DemoFrames, None, None, None, &[], &checkout).unwrap(), frames);
        let _ = std::fs::remove_dir_all(&d);
    }
}
