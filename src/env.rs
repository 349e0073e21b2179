//! The environment: every variable the library reads, parsed into typed options in one place,
//! once, when a `GpuContext` is created (the adapter's) or a `Detector` is created without its
//! own [`Tuning`] (the tuning knobs). A malformed value is an [`Error::InvalidOption`] naming
//! the variable and what it allows; an empty value counts as unset.

use crate::error::{Error, Result};
use crate::kernels::{KernelProfile, Packing, Tuning, BLOCK_COLUMNS, BLOCK_ROWS, DW_RX, DW_RY};

/// Backend: `vulkan`, `metal`, `dx12`, `gl` or `all` (wgpu's `WGPU_BACKEND` as a fallback).
pub const BACKEND: &str = "GATED_SSD_BACKEND";
/// Adapter: a case-insensitive substring of its name (fallback `WGPU_ADAPTER_NAME`).
pub const ADAPTER: &str = "GATED_SSD_ADAPTER";
/// [`Tuning::kernels`]: `tiled`, `blocked` (or `register-blocked`), `subgroup`.
pub const KERNELS: &str = "GATED_SSD_KERNELS";
/// [`Tuning::block`]: `rm,cn`.
pub const RB: &str = "GATED_SSD_RB";
/// [`Tuning::wide_pointwise`]: `16` (on) or `8`.
pub const PW_CN: &str = "GATED_SSD_PW_CN";
/// [`Tuning::wide_dense`]: `16` (on) or `8`.
pub const CONV_CN: &str = "GATED_SSD_CONV_CN";
/// [`Tuning::dw_rx`]: `4` or `8`.
pub const DW_RX_VAR: &str = "GATED_SSD_DW_RX";
/// [`Tuning::dw_ry`]: `1`, `2` or `4`.
pub const DW_RY_VAR: &str = "GATED_SSD_DW_RY";
/// [`Tuning::dw_subgroups`]: `1` or `0`.
pub const DW_SG: &str = "GATED_SSD_DW_SG";
/// [`Tuning::f16`]: `1` or `0`.
pub const F16: &str = "GATED_SSD_F16";
/// [`Tuning::f16_packed`]: `1` or `rule` (where measured faster), `0` or `all`.
pub const F16_PACKED: &str = "GATED_SSD_F16_PACKED";
/// [`Tuning::fuse`]: `1` or `0`.
pub const FUSE: &str = "GATED_SSD_FUSE";
/// [`Tuning::pool_subgroups`]: `1` or `0`.
pub const POOL_SG: &str = "GATED_SSD_POOL_SG";

/// The one read of the process environment; empty counts as unset.
fn read(name: &str) -> Option<String> {
    std::env::var(name).ok().filter(|v| !v.trim().is_empty())
}

/// The adapter choice of the environment: (backend, adapter name), each falling back to
/// wgpu's own variable.
pub(crate) fn gpu_vars() -> (Option<String>, Option<String>) {
    (read(BACKEND).or_else(|| read("WGPU_BACKEND")), read(ADAPTER).or_else(|| read("WGPU_ADAPTER_NAME")))
}

impl Tuning {
    /// The built-in rules with every knob the environment sets.
    pub fn from_env() -> Result<Tuning> {
        Self::from_vars(read)
    }

    /// The built-in rules with every knob `lookup` gives a value for, parsed as the environment
    /// variable of that name is (for tools that try several settings in one process).
    pub fn from_vars(lookup: impl Fn(&str) -> Option<String>) -> Result<Tuning> {
        let get =
            |name: &'static str| lookup(name).map(|v| (name, v.trim().to_string())).filter(|(_, v)| !v.is_empty());
        let mut t = Tuning::default();
        if let Some((n, v)) = get(KERNELS) {
            t.kernels = Some(match v.to_ascii_lowercase().as_str() {
                "tiled" => KernelProfile::Tiled,
                "blocked" | "register-blocked" => KernelProfile::RegisterBlocked,
                "subgroup" => KernelProfile::RegisterBlockedSubgroup,
                _ => return Err(invalid(n, &v, "tiled, blocked or subgroup")),
            });
        }
        if let Some((n, v)) = get(RB) {
            t.block = Some(parse_block(&v).ok_or_else(|| invalid(n, &v, "rm,cn with rm 2|4|8 and cn 1|2|4|8"))?);
        }
        for (name, field) in [(PW_CN, &mut t.wide_pointwise), (CONV_CN, &mut t.wide_dense)] {
            if let Some((n, v)) = get(name) {
                *field = choice(n, &v, &[8, 16])? == 16;
            }
        }
        if let Some((n, v)) = get(DW_RX_VAR) {
            t.dw_rx = Some(choice(n, &v, &DW_RX)?);
        }
        if let Some((n, v)) = get(DW_RY_VAR) {
            t.dw_ry = Some(choice(n, &v, &DW_RY)?);
        }
        for (name, field) in
            [(DW_SG, &mut t.dw_subgroups), (F16, &mut t.f16), (FUSE, &mut t.fuse), (POOL_SG, &mut t.pool_subgroups)]
        {
            if let Some((n, v)) = get(name) {
                *field = switch(n, &v)?;
            }
        }
        if let Some((n, v)) = get(F16_PACKED) {
            t.f16_packed = match v.to_ascii_lowercase().as_str() {
                "all" => Packing::All,
                "rule" => Packing::Measured,
                _ => match switch(n, &v).map_err(|_| invalid(n, &v, "1 (or rule: where measured faster), 0 or all"))? {
                    true => Packing::Measured,
                    false => Packing::Off,
                },
            };
        }
        Ok(t)
    }
}

fn invalid(name: &'static str, value: &str, allowed: &str) -> Error {
    Error::InvalidOption { option: name, reason: format!("{value:?} is not {allowed}") }
}

/// `1`/`on`/`true`/`yes` or `0`/`off`/`false`/`no`.
fn switch(name: &'static str, v: &str) -> Result<bool> {
    match v.to_ascii_lowercase().as_str() {
        "0" | "off" | "false" | "no" => Ok(false),
        "1" | "on" | "true" | "yes" => Ok(true),
        _ => Err(invalid(name, v, "1 or 0")),
    }
}

/// One of `allowed`.
fn choice(name: &'static str, v: &str, allowed: &[u32]) -> Result<u32> {
    let words: Vec<String> = allowed.iter().map(u32::to_string).collect();
    v.parse().ok().filter(|x| allowed.contains(x)).ok_or_else(|| invalid(name, v, &words.join(" or ")))
}

/// `rm,cn` within the block sizes the kernels are built for.
fn parse_block(v: &str) -> Option<(u32, u32)> {
    let (a, b) = v.split_once(',')?;
    let (rm, cn) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    (BLOCK_ROWS.contains(&rm) && BLOCK_COLUMNS.contains(&cn)).then_some((rm, cn))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn from(pairs: &[(&str, &str)]) -> Result<Tuning> {
        Tuning::from_vars(|k| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string()))
    }

    #[test]
    fn nothing_set_is_the_built_in_rules() {
        assert_eq!(from(&[]).unwrap(), Tuning::default());
        assert_eq!(from(&[(RB, " "), (FUSE, "")]).unwrap(), Tuning::default(), "empty counts as unset");
    }

    #[test]
    fn every_knob_parses() {
        let t = from(&[
            (KERNELS, "Blocked"),
            (RB, "8, 2"),
            (PW_CN, "8"),
            (CONV_CN, "16"),
            (DW_RX_VAR, "4"),
            (DW_RY_VAR, "2"),
            (DW_SG, "0"),
            (F16, "yes"),
            (F16_PACKED, "all"),
            (FUSE, "off"),
            (POOL_SG, "0"),
        ])
        .unwrap();
        let want = Tuning {
            kernels: Some(KernelProfile::RegisterBlocked),
            block: Some((8, 2)),
            wide_pointwise: false,
            wide_dense: true,
            dw_rx: Some(4),
            dw_ry: Some(2),
            dw_subgroups: false,
            f16: true,
            f16_packed: Packing::All,
            fuse: false,
            pool_subgroups: false,
        };
        assert_eq!(t, want);
        assert_eq!(from(&[(F16_PACKED, "0")]).unwrap().f16_packed, Packing::Off);
        assert_eq!(from(&[(F16_PACKED, "1")]).unwrap().f16_packed, Packing::Measured);
        assert_eq!(from(&[(F16_PACKED, "rule")]).unwrap().f16_packed, Packing::Measured);
        want.validate().unwrap();
    }

    /// A malformed value names the variable, the value and what is allowed.
    #[test]
    fn malformed_values_are_typed_errors() {
        let cases = [
            (KERNELS, "gpu", "tiled, blocked or subgroup"),
            (RB, "8,3", "rm,cn"),
            (RB, "8", "rm,cn"),
            (PW_CN, "12", "8 or 16"),
            (DW_RX_VAR, "5", "4 or 8"),
            (DW_RY_VAR, "x", "1 or 2 or 4"),
            (DW_SG, "maybe", "1 or 0"),
            (F16_PACKED, "some", "0 or all"),
            (FUSE, "2", "1 or 0"),
        ];
        for (name, value, allowed) in cases {
            match from(&[(name, value)]) {
                Err(Error::InvalidOption { option, reason }) => {
                    assert_eq!(option, name);
                    assert!(reason.contains(&format!("{value:?}")) && reason.contains(allowed), "{name}: {reason}");
                }
                other => panic!("{name}={value}: {other:?}"),
            }
        }
    }

    #[test]
    fn fields_set_directly_are_validated() {
        for t in [
            Tuning { block: Some((3, 2)), ..Tuning::default() },
            Tuning { block: Some((8, 16)), ..Tuning::default() },
            Tuning { dw_rx: Some(6), ..Tuning::default() },
            Tuning { dw_ry: Some(8), ..Tuning::default() },
        ] {
            assert!(matches!(t.validate(), Err(Error::InvalidOption { .. })), "{t:?}");
        }
    }
}
