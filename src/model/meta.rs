//! What a weights file says besides its tensors: the architecture, class names, recommended
//! thresholds and input normalisation, from its metadata (with the defaults noted).

use crate::arch;
use crate::error::{Result, WeightsProblem};
use crate::weights::WeightFile;

/// What a weights file holds besides tensors.
#[derive(Debug, Clone)]
pub struct ModelInfo {
    pub arch: &'static str,
    /// Class names, background first.
    pub classes: Vec<String>,
    pub gate_width: u32,
    /// The trained model's recommended gate threshold, when the file has one.
    pub gate_threshold: Option<f32>,
    /// The early gate's width, when the file has one (`gate_early.*` on the features.5 tap).
    pub early_gate_width: Option<u32>,
    /// Its recommended threshold (metadata `early_gate_threshold`).
    pub early_gate_threshold: Option<f32>,
    /// The trained model's recommended score for showing a detection (metadata
    /// `score_threshold`), when the file has one. The detector itself keeps torchvision's 0.01
    /// unless told otherwise; the six-camera demo draws from this score.
    pub score_threshold: Option<f32>,
    pub image_mean: [f32; 3],
    pub image_std: [f32; 3],
    /// Notes about defaults taken for missing metadata.
    pub notes: Vec<String>,
    pub metadata: std::collections::BTreeMap<String, String>,
}

fn parse_floats3(s: &str) -> Option<[f32; 3]> {
    let v: Vec<f32> = s.split(',').map(|p| p.trim().parse().ok()).collect::<Option<_>>()?;
    (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| [v[0], v[1], v[2]])
}

/// Read the metadata: arch, classes, gate threshold, optional normalisation.
pub(super) fn model_info(wf: &WeightFile, num_classes: usize, gate_width: u32) -> Result<ModelInfo> {
    let md = wf.metadata();
    let meta_err = |key: &str, reason: String| wf.err(WeightsProblem::Metadata { key: key.to_string(), reason });
    let mut notes = Vec::new();
    let arch = match md.get("arch") {
        Some(a) => {
            arch::arch_by_name(a)
                .ok_or_else(|| {
                    wf.err(WeightsProblem::UnknownArch {
                        found: a.clone(),
                        known: arch::ARCHS.iter().map(|a| a.name).collect::<Vec<_>>().join(", "),
                    })
                })?
                .name
        }
        None => {
            // A plain `save_file(model.state_dict())` has no metadata: the squeeze-excitation
            // tensors tell the two backbones apart.
            let a = if wf.contains("backbone.features.1.0.block.1.fc1.weight") {
                "efficientnet_b0"
            } else {
                "efficientnet_lite0"
            };
            notes.push(format!("no `arch` metadata; the tensors are those of {a}"));
            a
        }
    };
    let classes: Vec<String> = match md.get("classes") {
        Some(c) => c.split(',').map(|s| s.trim().to_string()).collect(),
        None => {
            notes.push(format!("no `classes` metadata; {num_classes} classes named by index"));
            if num_classes == 2 {
                vec!["background".into(), "person".into()]
            } else {
                (0..num_classes).map(|i| if i == 0 { "background".into() } else { format!("class{i}") }).collect()
            }
        }
    };
    if classes.len() != num_classes {
        return Err(meta_err(
            "classes",
            format!("lists {} classes but the classification heads predict {num_classes}", classes.len()),
        ));
    }
    let unit = |key: &str| -> Result<Option<f32>> {
        match md.get(key) {
            Some(s) => match s.trim().parse::<f32>() {
                Ok(t) if (0.0..=1.0).contains(&t) => Ok(Some(t)),
                _ => Err(meta_err(key, format!("{s:?} is not a probability in [0, 1]"))),
            },
            None => Ok(None),
        }
    };
    let gate_threshold = unit("gate_threshold")?;
    let early_gate_threshold = unit("early_gate_threshold")?;
    let score_threshold = unit("score_threshold")?;
    let norm = |key: &str, default: [f32; 3]| -> Result<[f32; 3]> {
        match md.get(key) {
            Some(s) => {
                parse_floats3(s).ok_or_else(|| meta_err(key, format!("{s:?} is not three comma-separated numbers")))
            }
            None => Ok(default),
        }
    };
    let image_mean = norm("image_mean", [0.485, 0.456, 0.406])?;
    let image_std = norm("image_std", [0.229, 0.224, 0.225])?;
    if image_std.iter().any(|s| *s <= 0.0) {
        return Err(meta_err("image_std", "must be positive".into()));
    }
    Ok(ModelInfo {
        arch,
        classes,
        gate_width,
        gate_threshold,
        early_gate_width: None,
        early_gate_threshold,
        score_threshold,
        image_mean,
        image_std,
        notes,
        metadata: md.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
    })
}
