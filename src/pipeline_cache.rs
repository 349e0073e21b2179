//! The persistent pipeline cache: the driver's compiled pipelines kept on disk between runs,
//! so a second start skips most of the shader compilation that dominates load time.
//!
//! Where the adapter has `wgpu::Features::PIPELINE_CACHE` (Vulkan), [`GpuContext`] creates a
//! `wgpu::PipelineCache` from `<cache dir>/<adapter key>-<hash>.bin`, every pipeline is
//! compiled through it, and the detector writes it back after loading. The cache folder is
//! [`ENV_CACHE_DIR`], else `$XDG_CACHE_HOME/gated-ssd`, else `~/.cache/gated-ssd`;
//! [`ENV_PIPELINE_CACHE`]`=0` turns the cache off.
//!
//! The file name carries wgpu's adapter key (vendor and device) and a hash of the adapter's
//! name, driver, driver version, backend and this crate's and wgpu's versions, so a driver
//! update or a new release starts a fresh file. The file wraps wgpu's data in a small header
//! with its length and checksum: a truncated, corrupt or foreign file is ignored (the cache
//! starts empty), and wgpu's own validation (`fallback: true`) drops data it cannot use. The
//! file is written to a temporary name and renamed, so a reader never sees half a file.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::gpu::GpuContext;

/// Environment variable: `0` (or `off`) neither reads nor writes the pipeline cache.
pub const ENV_PIPELINE_CACHE: &str = "GATED_SSD_PIPELINE_CACHE";
/// Environment variable: the folder of the pipeline cache.
pub const ENV_CACHE_DIR: &str = "GATED_SSD_CACHE_DIR";

const MAGIC: &[u8; 8] = b"GSSDPC01";
const HEADER: usize = 8 + 8 + 8;
/// The wgpu release the cache data comes from (Cargo.toml pins it).
const WGPU_VERSION: &str = "30.0.2";

/// The pipeline cache of one context, or why there is none.
pub(crate) enum PersistentCache {
    Off(String),
    On(DiskCache),
}

pub(crate) struct DiskCache {
    cache: wgpu::PipelineCache,
    path: PathBuf,
    /// Checksum of the data the file holds now (None: no valid file), to skip rewriting it.
    on_disk: Mutex<Option<u64>>,
    /// What happened when it was read, and the last write, for `gated-ssd info`.
    state: Mutex<String>,
}

impl PersistentCache {
    /// The feature to request from an adapter offering `have` (none when the cache is off).
    pub(crate) fn feature(have: wgpu::Features) -> wgpu::Features {
        if env_off() {
            wgpu::Features::empty()
        } else {
            have & wgpu::Features::PIPELINE_CACHE
        }
    }

    /// Open the cache file for `info`'s adapter on `device` (created with `features`).
    pub(crate) fn open(device: &wgpu::Device, info: &wgpu::AdapterInfo, features: wgpu::Features) -> Self {
        if env_off() {
            return PersistentCache::Off(format!("off ({ENV_PIPELINE_CACHE}=0)"));
        }
        if !features.contains(wgpu::Features::PIPELINE_CACHE) {
            return PersistentCache::Off("none (the adapter lacks PIPELINE_CACHE)".into());
        }
        let (Some(dir), Some(key)) = (cache_dir(), wgpu::util::pipeline_cache_key(info)) else {
            return PersistentCache::Off("none (no cache folder: set GATED_SSD_CACHE_DIR or HOME)".into());
        };
        let path = dir.join(format!("{key}-{:016x}.bin", fnv1a64(identity(info).as_bytes())));
        let (data, state) = match std::fs::read(&path) {
            Ok(bytes) => match unwrap(&bytes) {
                Ok(payload) => (Some(payload.to_vec()), format!("{} (read {} bytes)", path.display(), bytes.len())),
                Err(why) => (None, format!("{} (ignored: {why})", path.display())),
            },
            Err(_) => (None, format!("{} (new)", path.display())),
        };
        let on_disk = data.as_deref().map(fnv1a64);
        // SAFETY: the data is what `PipelineCache::get_data` returned for an adapter with the
        // same wgpu pipeline cache key (it is in the file name), checked intact by our
        // checksum; wgpu validates its own header against this device and, with `fallback`,
        // starts an empty cache instead of using data it rejects.
        let cache = unsafe {
            device.create_pipeline_cache(&wgpu::PipelineCacheDescriptor {
                label: Some("gated-ssd pipeline cache"),
                data: data.as_deref(),
                fallback: true,
            })
        };
        PersistentCache::On(DiskCache { cache, path, on_disk: Mutex::new(on_disk), state: Mutex::new(state) })
    }

    fn disk(&self) -> Option<&DiskCache> {
        match self {
            PersistentCache::On(d) => Some(d),
            PersistentCache::Off(_) => None,
        }
    }
}

impl GpuContext {
    /// Where the persistent pipeline cache lives and what loading it did (or why there is
    /// none), e.g. `~/.cache/gated-ssd/wgpu_pipeline_cache_vulkan_65541_0-….bin (read 524312 bytes)`.
    pub fn pipeline_cache_state(&self) -> String {
        match &self.pipeline_cache {
            PersistentCache::Off(why) => why.clone(),
            PersistentCache::On(d) => d.state.lock().map(|s| s.clone()).unwrap_or_default(),
        }
    }

    /// The cache to pass to pipeline descriptors.
    pub(crate) fn wgpu_pipeline_cache(&self) -> Option<&wgpu::PipelineCache> {
        self.pipeline_cache.disk().map(|d| &d.cache)
    }

    /// Write the cache back when its data changed. Best effort: a cache that cannot be
    /// written costs the next start time, not this run's result, so failures are only noted
    /// in [`GpuContext::pipeline_cache_state`].
    pub(crate) fn save_pipeline_cache(&self) {
        let Some(d) = self.pipeline_cache.disk() else { return };
        let Some(data) = d.cache.get_data() else { return };
        let sum = fnv1a64(&data);
        let Ok(mut on_disk) = d.on_disk.lock() else { return };
        if *on_disk == Some(sum) {
            return;
        }
        let note = match write_atomically(&d.path, &wrap(&data)) {
            Ok(()) => {
                *on_disk = Some(sum);
                format!("{} (wrote {} bytes)", d.path.display(), data.len() + HEADER)
            }
            Err(e) => format!("{} (not written: {e})", d.path.display()),
        };
        if let Ok(mut s) = d.state.lock() {
            *s = note;
        }
    }
}

fn env_off() -> bool {
    std::env::var(ENV_PIPELINE_CACHE).is_ok_and(|v| matches!(v.trim(), "0" | "off" | "false" | "no"))
}

fn cache_dir() -> Option<PathBuf> {
    let nonempty = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    nonempty(ENV_CACHE_DIR)
        .or_else(|| nonempty("XDG_CACHE_HOME").map(|d| d.join("gated-ssd")))
        .or_else(|| nonempty("HOME").map(|d| d.join(".cache").join("gated-ssd")))
        .or_else(|| nonempty("LOCALAPPDATA").map(|d| d.join("gated-ssd")))
}

/// What must match for cached pipelines to be reused, beyond wgpu's key.
fn identity(info: &wgpu::AdapterInfo) -> String {
    format!(
        "{}|{:?}|{}|{}|{}|{}|gated-ssd {}|wgpu {WGPU_VERSION}",
        info.name,
        info.backend,
        info.vendor,
        info.device,
        info.driver,
        info.driver_info,
        env!("CARGO_PKG_VERSION")
    )
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// `MAGIC`, payload length and checksum (little-endian u64), payload.
fn wrap(payload: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(HEADER + payload.len());
    v.extend_from_slice(MAGIC);
    v.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    v.extend_from_slice(&fnv1a64(payload).to_le_bytes());
    v.extend_from_slice(payload);
    v
}

/// The payload of a file written by [`wrap`], or why it is not one.
fn unwrap(file: &[u8]) -> Result<&[u8], &'static str> {
    if file.len() < HEADER || &file[..8] != MAGIC {
        return Err("not a gated-ssd pipeline cache");
    }
    let word = |i: usize| u64::from_le_bytes(file[i..i + 8].try_into().unwrap_or([0; 8]));
    let payload = &file[HEADER..];
    if word(8) != payload.len() as u64 {
        return Err("truncated or extended");
    }
    if word(16) != fnv1a64(payload) {
        return Err("checksum mismatch");
    }
    Ok(payload)
}

fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    // A name of our own per process: two runs saving at once each rename a whole file.
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrapped_data_round_trips_and_damage_is_refused() {
        let payload: Vec<u8> = (0..5000u32).map(|i| (i * 7 + 3) as u8).collect();
        let file = wrap(&payload);
        assert_eq!(unwrap(&file), Ok(&payload[..]));
        assert_eq!(unwrap(&wrap(&[])), Ok(&[][..]));
        let mut flipped = file.clone();
        flipped[HEADER + 1234] ^= 0x10;
        assert_eq!(unwrap(&flipped), Err("checksum mismatch"));
        assert_eq!(unwrap(&file[..file.len() - 1]), Err("truncated or extended"));
        let mut longer = file.clone();
        longer.push(0);
        assert_eq!(unwrap(&longer), Err("truncated or extended"));
        assert!(unwrap(b"GSSDPC01").is_err(), "header cut short");
        assert!(unwrap(&file[1..]).is_err(), "bad magic");
        assert!(unwrap(b"").is_err());
    }

    #[test]
    fn atomic_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("gated-ssd-pcache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("sub/cache.bin");
        write_atomically(&path, b"first").unwrap();
        write_atomically(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> =
            std::fs::read_dir(path.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("cache.bin")]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn identity_changes_with_the_driver() {
        let a = wgpu::AdapterInfo {
            name: "llvmpipe".into(),
            vendor: 0x10005,
            device: 0,
            device_type: wgpu::DeviceType::Cpu,
            driver: "llvmpipe".into(),
            driver_info: "Mesa 22.3.6".into(),
            backend: wgpu::Backend::Vulkan,
            ..wgpu::AdapterInfo::new(wgpu::DeviceType::Cpu, wgpu::Backend::Vulkan)
        };
        let mut b = a.clone();
        b.driver_info = "Mesa 23.0.0".into();
        assert_ne!(fnv1a64(identity(&a).as_bytes()), fnv1a64(identity(&b).as_bytes()));
    }
}
