//! Reliability of the library (issue 7): bad weights files, odd images, batch shapes, GPU
//! faults and threads. Every bad input gives a typed error with its context (file, tensor,
//! frame) and never a panic; every result that could be computed is kept.
//!
//! The CLI-level checks are in `reliability_cli.rs`, the bounded weights fuzzing in
//! `reliability_fuzz.rs`, the long run in `reliability_longrun.rs`; `docs/RELIABILITY.md`
//! maps each case to its test.

mod common;

use std::sync::{Arc, OnceLock};

use common::{ctx, serialize, synth_tensors, OwnedTensor};
use gated_ssd::weights::WeightFile;
use gated_ssd::{
    model, Detector, DetectorOptions, Error, Frame, FrameSource, GateMode, GpuContext, GpuOptions, WeightsProblem,
};
use safetensors::tensor::Dtype;

const B0: &str = "efficientnet_b0";
const NAME: &str = "broken.safetensors";

// ---- weights ------------------------------------------------------------------------------

/// The synth-v1 b0 tensors, generated once per test binary.
fn b0_tensors() -> &'static [OwnedTensor] {
    static T: OnceLock<Vec<OwnedTensor>> = OnceLock::new();
    T.get_or_init(|| synth_tensors(B0).0)
}

fn clone_tensors() -> Vec<OwnedTensor> {
    b0_tensors()
        .iter()
        .map(|t| OwnedTensor { name: t.name.clone(), shape: t.shape.clone(), dtype: t.dtype, data: t.data.clone() })
        .collect()
}

const META: &[(&str, &str)] = &[("arch", B0), ("classes", "background,person")];

fn good_bytes() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| serialize(b0_tensors(), META))
}

/// Parse and build from bytes, returning the weights problem (panics if it loads or fails
/// otherwise: the caller expects a weights error).
fn problem(bytes: Vec<u8>) -> (WeightsProblem, String) {
    let r = WeightFile::from_bytes(bytes, NAME).and_then(|wf| model::build(&wf).map(|_| ()));
    match r {
        Ok(()) => panic!("broken weights loaded"),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains(NAME), "message does not name the file: {msg}");
            match e {
                Error::Weights { file, problem } => {
                    assert_eq!(file, NAME);
                    (problem, msg)
                }
                other => panic!("not a weights error: {other:?}"),
            }
        }
    }
}

/// Edit the synth tensors, serialise with `meta`, and return the weights problem.
fn problem_with(edit: impl FnOnce(&mut Vec<OwnedTensor>), meta: &[(&str, &str)]) -> (WeightsProblem, String) {
    let mut t = clone_tensors();
    edit(&mut t);
    problem(serialize(&t, meta))
}

fn find<'a>(t: &'a mut [OwnedTensor], name: &str) -> &'a mut OwnedTensor {
    t.iter_mut().find(|t| t.name == name).unwrap_or_else(|| panic!("synth has no {name}"))
}

#[test]
fn good_synth_weights_build() {
    let wf = WeightFile::from_bytes(good_bytes().to_vec(), NAME).expect("parses");
    let g = model::build(&wf).expect("builds");
    assert_eq!(g.info.arch, B0);
    assert_eq!(g.info.classes, ["background", "person"]);
}

#[test]
fn missing_weights_file_is_an_io_error_naming_the_path() {
    let path = std::env::temp_dir().join("gated-ssd-reliability-no-such-file.safetensors");
    let e = Detector::from_path(ctx(), &path, DetectorOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(&e, Error::Weights { problem: WeightsProblem::Io(_), .. }), "{e:?}");
    assert!(msg.contains(&path.display().to_string()), "{msg}");
}

#[test]
fn tiny_file_on_disk_is_a_format_error() {
    let path = std::env::temp_dir().join(format!("gated-ssd-reliability-tiny-{}.safetensors", std::process::id()));
    std::fs::write(&path, b"abc").unwrap();
    let e = WeightFile::open(&path).unwrap_err();
    std::fs::remove_file(&path).ok();
    assert!(matches!(&e, Error::Weights { problem: WeightsProblem::Format(_), .. }), "{e:?}");
    assert!(e.to_string().contains(&path.display().to_string()));
}

#[test]
fn not_safetensors_is_a_format_error() {
    for bytes in [
        Vec::new(),
        b"hello, I am not a safetensors file at all".to_vec(),
        std::fs::read(common::fixtures().join("images/rgb_300x300.png")).unwrap(),
        vec![0u8; 4096],
    ] {
        let (p, msg) = problem(bytes);
        assert!(matches!(p, WeightsProblem::Format(_)), "{msg}");
    }
}

#[test]
fn truncated_files_are_format_errors() {
    let good = good_bytes();
    let header = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    for cut in [4, 8, 9, 8 + header / 2, 8 + header, 8 + header + 1000, good.len() / 2, good.len() - 1] {
        let (p, msg) = problem(good[..cut].to_vec());
        assert!(matches!(p, WeightsProblem::Format(_)), "cut at {cut}: {msg}");
    }
    // Extra bytes after the data are refused too.
    let mut long = good.to_vec();
    long.extend_from_slice(&[0; 16]);
    assert!(matches!(problem(long).0, WeightsProblem::Format(_)));
}

#[test]
fn corrupt_header_is_a_format_error() {
    let good = good_bytes();
    let header = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    // Garbage inside the JSON, invalid UTF-8, and a header that is valid JSON but not a
    // tensor table.
    let mut a = good.to_vec();
    a[8 + header / 3..8 + header / 3 + 7].copy_from_slice(b"}}{{]]\"");
    let mut b = good.to_vec();
    b[8 + 1] = 0xff;
    let mut c = good.to_vec();
    let json = b"[1, 2, 3]";
    c[8..8 + json.len()].copy_from_slice(json);
    c[8 + json.len()..8 + header].fill(b' ');
    // Offsets that point past the data.
    let text = std::str::from_utf8(&good[8..8 + header]).unwrap();
    let i = text.find("\"data_offsets\":[").unwrap() + "\"data_offsets\":[".len();
    let mut d = good.to_vec();
    d[8 + i] = b'9';
    for (what, bytes) in [("garbage", a), ("utf8", b), ("array", c), ("offsets", d)] {
        let (p, msg) = problem(bytes);
        assert!(matches!(p, WeightsProblem::Format(_)), "{what}: {msg}");
    }
}

#[test]
fn absurd_header_size_is_a_format_error_without_allocating() {
    for n in [u64::MAX, 1 << 40, 200 << 20, (good_bytes().len() as u64) + 1] {
        let mut bytes = good_bytes()[..4096].to_vec();
        bytes[..8].copy_from_slice(&n.to_le_bytes());
        let (p, msg) = problem(bytes);
        assert!(matches!(p, WeightsProblem::Format(_)), "header size {n}: {msg}");
    }
}

#[test]
fn missing_tensor_is_named() {
    let name = "backbone.features.3.1.block.3.1.running_var";
    let (p, msg) = problem_with(|t| t.retain(|t| t.name != name), META);
    assert_eq!(p, WeightsProblem::Missing { tensor: name.into() }, "{msg}");
    assert!(msg.contains(name));
    // The first classification head is read first (it gives the class count).
    let head = "head.classification_head.module_list.0.weight";
    let (p, _) = problem_with(|t| t.retain(|t| t.name != head), META);
    assert_eq!(p, WeightsProblem::Missing { tensor: head.into() });
}

#[test]
fn wrong_shape_is_named_with_expected_and_found() {
    let name = "backbone.features.0.0.weight";
    let (p, msg) = problem_with(|t| find(t, name).shape = vec![32, 27, 1, 1], META);
    match p {
        WeightsProblem::Shape { tensor, found, .. } => {
            assert_eq!(tensor, name);
            assert_eq!(found, [32, 27, 1, 1]);
        }
        other => panic!("{other:?}: {msg}"),
    }
    assert!(msg.contains(name) && msg.contains("[32, 3, 3, 3]"), "{msg}");
    // A classification head whose width is not a whole number of classes per anchor.
    let head = "head.classification_head.module_list.0.weight";
    let (p, msg) = problem_with(
        |t| {
            let h = find(t, head);
            h.shape = vec![7, 40, 3, 3];
            h.data.truncate(7 * 40 * 9 * 4);
        },
        META,
    );
    assert!(matches!(&p, WeightsProblem::Shape { tensor, .. } if tensor == head), "{msg}");
    // A whole number of classes per anchor but the wrong input width: refused on the whole
    // shape before the class count is used (no class names are built for a malformed head).
    let (p, msg) = problem_with(
        |t| {
            let h = find(t, head);
            h.shape = vec![4 * 1000, 1, 1, 1];
            h.data.resize(4 * 1000 * 4, 0);
        },
        META,
    );
    match p {
        WeightsProblem::Shape { tensor, found, .. } => {
            assert_eq!((tensor.as_str(), found), (head, vec![4000, 1, 1, 1]))
        }
        other => panic!("{other:?}: {msg}"),
    }
    assert!(msg.contains("40, 3, 3]"), "{msg}");
}

#[test]
fn wrong_dtype_is_named() {
    let name = "backbone.features.2.0.block.0.1.weight";
    for (dtype, size) in [(Dtype::F64, 8), (Dtype::I32, 4), (Dtype::U8, 1), (Dtype::BOOL, 1)] {
        let (p, msg) = problem_with(
            |t| {
                let x = find(t, name);
                let n: usize = x.shape.iter().product();
                x.dtype = dtype;
                x.data = vec![0; n * size];
            },
            META,
        );
        assert_eq!(p, WeightsProblem::Dtype { tensor: name.into(), found: format!("{dtype:?}") }, "{msg}");
    }
}

#[test]
fn f16_and_bf16_weights_are_accepted() {
    for dtype in [Dtype::F16, Dtype::BF16] {
        let mut t = clone_tensors();
        for x in t.iter_mut().filter(|x| x.dtype == Dtype::F32) {
            let v: &[f32] = bytemuck::cast_slice(&x.data);
            x.data = match dtype {
                Dtype::F16 => v.iter().flat_map(|f| half::f16::from_f32(*f).to_le_bytes()).collect(),
                _ => v.iter().flat_map(|f| half::bf16::from_f32(*f).to_le_bytes()).collect(),
            };
            x.dtype = dtype;
        }
        let wf = WeightFile::from_bytes(serialize(&t, META), NAME).unwrap();
        model::build(&wf).unwrap_or_else(|e| panic!("{dtype:?}: {e}"));
    }
}

fn set_f32(t: &mut OwnedTensor, index: usize, v: f32) {
    t.data[4 * index..4 * index + 4].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn non_finite_values_are_named_with_their_index() {
    let name = "backbone.features.5.2.block.1.0.weight";
    for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let (p, msg) = problem_with(|t| set_f32(find(t, name), 17, v), META);
        match p {
            WeightsProblem::NonFinite { tensor, index, value } => {
                assert_eq!((tensor.as_str(), index), (name, 17), "{msg}");
                assert!(value.is_nan() == v.is_nan() && (v.is_nan() || value == v));
            }
            other => panic!("{other:?}"),
        }
    }
    // In an F16 tensor too (F16 has its own infinities), and in a BatchNorm statistic.
    let gate = "gate.fc.bias";
    let (p, _) = problem_with(
        |t| {
            let x = find(t, gate);
            x.dtype = Dtype::F16;
            x.data = [half::f16::ONE, half::f16::INFINITY].iter().flat_map(|h| h.to_le_bytes()).collect();
        },
        META,
    );
    assert!(matches!(&p, WeightsProblem::NonFinite { tensor, index: 1, .. } if tensor == gate), "{p:?}");
    let var = "backbone.features.1.0.block.0.1.running_mean";
    let (p, _) = problem_with(|t| set_f32(find(t, var), 0, f32::NAN), META);
    assert!(matches!(&p, WeightsProblem::NonFinite { tensor, index: 0, .. } if tensor == var), "{p:?}");
}

#[test]
fn negative_batchnorm_variance_is_named() {
    let var = "backbone.features.4.1.block.1.1.running_var";
    let (p, msg) = problem_with(|t| set_f32(find(t, var), 3, -0.5), META);
    assert!(matches!(&p, WeightsProblem::Metadata { key, .. } if key == var), "{msg}");
    assert!(msg.contains("channel 3"), "{msg}");
}

#[test]
fn unknown_arch_lists_the_known_ones() {
    let (p, msg) = problem_with(|_| {}, &[("arch", "resnet50"), ("classes", "background,person")]);
    match p {
        WeightsProblem::UnknownArch { found, known } => {
            assert_eq!(found, "resnet50");
            assert!(known.contains("efficientnet_b0") && known.contains("efficientnet_lite0"), "{known}");
        }
        other => panic!("{other:?}: {msg}"),
    }
    // A known arch whose tensors are not these: the first tensor that differs is named.
    let (p, msg) = problem_with(|_| {}, &[("arch", "efficientnet_lite0"), ("classes", "background,person")]);
    assert!(
        matches!(p, WeightsProblem::Missing { .. } | WeightsProblem::Unexpected { .. } | WeightsProblem::Shape { .. }),
        "{msg}"
    );
}

#[test]
fn classes_that_do_not_match_the_heads_are_refused() {
    for classes in ["background,person,car", "person", ""] {
        let (p, msg) = problem_with(|_| {}, &[("arch", B0), ("classes", classes)]);
        assert!(matches!(&p, WeightsProblem::Metadata { key, .. } if key == "classes"), "{classes:?}: {msg}");
        assert!(msg.contains("heads predict 2"), "{msg}");
    }
}

#[test]
fn bad_metadata_values_are_named() {
    for (key, value) in [
        ("gate_threshold", "1.5"),
        ("gate_threshold", "NaN"),
        ("gate_threshold", "half"),
        ("image_mean", "0.5,0.5"),
        ("image_std", "0,0.2,0.2"),
        ("image_std", "inf,1,1"),
    ] {
        let meta = [("arch", B0), ("classes", "background,person"), (key, value)];
        let (p, msg) = problem_with(|_| {}, &meta);
        assert!(matches!(&p, WeightsProblem::Metadata { key: k, .. } if k == key), "{key}={value}: {msg}");
    }
}

#[test]
fn tensor_the_model_does_not_use_is_named() {
    let extra = "backbone.features.9.0.weight";
    let (p, msg) = problem_with(|t| t.push(common::f32_tensor(extra, &[4], &[0.0; 4])), META);
    assert_eq!(p, WeightsProblem::Unexpected { tensor: extra.into(), arch: B0.into() }, "{msg}");
}

/// Zero-element tensors make shapes free of the data: `[4 * 2^40, 0, 3, 3]` costs no bytes
/// but claims 2^40 classes. The loader must refuse it before anything sized by it is built.
#[test]
fn empty_tensor_with_a_huge_dimension_is_refused() {
    let head = "head.classification_head.module_list.0.weight";
    for meta in [&[("arch", B0)][..], META] {
        let (p, msg) = problem_with(
            |t| {
                let h = find(t, head);
                h.shape = vec![4 << 40, 0, 3, 3];
                h.data.clear();
            },
            meta,
        );
        assert!(matches!(&p, WeightsProblem::Shape { tensor, .. } if tensor == head), "{msg}");
    }
}

// ---- images ---------------------------------------------------------------------------------

fn fixture_image(name: &str) -> image::DynamicImage {
    common::load_image(&common::fixtures().join("images").join(name))
}

/// The five fixture images: 64x48 gray, 257x411 RGB, 300x300 RGB, 640x480 RGB, 120x90 RGBA.
fn fixture_images() -> Vec<image::DynamicImage> {
    ["gray_64x48.png", "rgb_257x411.png", "rgb_300x300.png", "rgb_640x480.png", "rgba_120x90.png"]
        .iter()
        .map(|n| fixture_image(n))
        .collect()
}

fn detector(opts: DetectorOptions) -> Detector {
    Detector::from_bytes(ctx(), good_bytes().to_vec(), NAME, opts).expect("synth weights load")
}

fn ungated(max_batch: u32) -> Detector {
    detector(DetectorOptions { gate: GateMode::Ungated, max_batch, ..Default::default() })
}

fn ok(r: &gated_ssd::Result<Frame>) -> &Frame {
    r.as_ref().unwrap_or_else(|e| panic!("frame failed: {e}"))
}

#[test]
fn empty_images_get_their_own_error_and_the_rest_are_processed() {
    let big = fixture_image("rgb_300x300.png");
    let images = vec![
        big.clone(),
        image::DynamicImage::new_rgb8(0, 0),
        image::DynamicImage::ImageRgb8(image::RgbImage::from_pixel(1, 1, image::Rgb([200, 30, 90]))),
        image::DynamicImage::new_luma8(7, 0),
        image::DynamicImage::new_rgba8(0, 5),
    ];
    let report = ungated(6).run(&images, false).expect("the call succeeds");
    assert_eq!(report.frames.len(), images.len());
    for i in [1, 3, 4] {
        match &report.frames[i] {
            Err(Error::Image { index, reason }) => {
                assert_eq!(*index, i);
                assert!(reason.contains("at least one pixel"), "{reason}");
            }
            other => panic!("image {i}: {other:?}"),
        }
    }
    let (f0, f2) = (ok(&report.frames[0]), ok(&report.frames[2]));
    assert_eq!((f0.width, f0.height), (300, 300));
    assert_eq!((f2.width, f2.height), (1, 1));
    assert!(f0.dispatched && f2.dispatched);
    assert!(f2.gate_prob.is_some_and(|p| p.is_finite()));
    for d in &f2.detections {
        assert!(d.bbox.iter().all(|v| (0.0..=1.0).contains(v)), "1x1 box outside the image: {d:?}");
    }
    assert_eq!(report.timing.batches, 1, "the two valid frames share one batch");
    // Only invalid images: no GPU work, every one an error.
    let report = ungated(6).run(&images[1..2], false).unwrap();
    assert!(report.frames[0].is_err() && report.timing.batches == 0);
}

/// A virtual image of any size that counts which pixels the detector reads.
struct Virtual {
    w: u32,
    h: u32,
    reads: std::cell::Cell<usize>,
    outside: std::cell::Cell<usize>,
    xs: std::cell::RefCell<std::collections::BTreeSet<u32>>,
    ys: std::cell::RefCell<std::collections::BTreeSet<u32>>,
}

impl Virtual {
    fn new(w: u32, h: u32) -> Self {
        Virtual { w, h, reads: 0.into(), outside: 0.into(), xs: Default::default(), ys: Default::default() }
    }
}

impl FrameSource for Virtual {
    fn dimensions(&self) -> (u32, u32) {
        (self.w, self.h)
    }
    fn rgb(&self, x: u32, y: u32) -> u32 {
        self.reads.set(self.reads.get() + 1);
        if x >= self.w || y >= self.h {
            self.outside.set(self.outside.get() + 1);
        }
        self.xs.borrow_mut().insert(x);
        self.ys.borrow_mut().insert(y);
        (x ^ y) & 0xff | ((x >> 3) & 0xff) << 8 | ((y >> 5) & 0xff) << 16
    }
}

/// However large the image, the detector reads at most 600 columns x 600 rows of it (the
/// bilinear taps of the 300x300 input), so memory and time do not grow with its size.
#[test]
fn huge_images_read_a_bounded_set_of_pixels() {
    let images = [Virtual::new(200_000, 150_000), Virtual::new(u32::MAX, 1), Virtual::new(1, u32::MAX)];
    let det = detector(DetectorOptions { gate: GateMode::Gated, gate_threshold: Some(1.0), ..Default::default() });
    let frames = det.detect(&images).expect("the call succeeds");
    for (img, f) in images.iter().zip(&frames) {
        let f = ok(f);
        assert_eq!((f.width, f.height), (img.w, img.h));
        assert!(f.gate_prob.is_some_and(|p| p.is_finite()));
        assert_eq!(img.outside.get(), 0, "{}x{}: read outside the image", img.w, img.h);
        assert!(img.reads.get() <= 4 * 300 * 300, "{}x{}: {} reads", img.w, img.h, img.reads.get());
        assert!(img.xs.borrow().len() <= 600 && img.ys.borrow().len() <= 600);
    }
}

/// Gray, gray+alpha, RGBA, 16-bit and float images are converted as PIL's `convert("RGB")`
/// does: the same picture in another colour type gives bit-identical results.
#[test]
fn colour_types_and_bit_depths_give_identical_results() {
    let rgb = fixture_image("rgb_257x411.png").to_rgb8();
    let gray = fixture_image("gray_64x48.png").to_luma8();
    let images = vec![
        image::DynamicImage::ImageRgb8(rgb.clone()),
        image::DynamicImage::ImageRgb8(rgb.clone()).to_rgba16().into(),
        image::DynamicImage::ImageRgb8(rgb).to_rgb32f().into(),
        image::DynamicImage::ImageLuma8(gray.clone()),
        image::DynamicImage::ImageLuma8(gray.clone()).to_luma_alpha16().into(),
        image::DynamicImage::ImageLuma8(gray).to_rgb8().into(),
    ];
    let frames = ungated(6).detect(&images).expect("the call succeeds");
    for (reference, same) in [(0, 1), (0, 2), (3, 4), (3, 5)] {
        assert_eq!(
            ok(&frames[same]),
            ok(&frames[reference]),
            "{:?} differs from {:?}",
            images[same].color(),
            images[reference].color()
        );
    }
    assert!(!ok(&frames[0]).detections.is_empty(), "the comparison needs detections to compare");
}

// ---- batches --------------------------------------------------------------------------------

#[test]
fn empty_batch_is_an_empty_result() {
    let det = ungated(6);
    let none: [image::DynamicImage; 0] = [];
    let report = det.run(&none, true).expect("empty call");
    assert!(report.frames.is_empty() && report.raw.is_empty());
    assert_eq!((report.timing.frames, report.timing.batches), (0, 0));
}

/// Five images of mixed sizes and colour types through a detector whose batches hold two:
/// three batches, and each frame's result bit-identical to running it alone.
#[test]
fn long_inputs_are_split_into_batches_and_match_single_frame_runs() {
    let images = fixture_images();
    let det = ungated(2);
    assert_eq!(det.max_batch(), 2);
    let report = det.run(&images, true).expect("batched call");
    assert_eq!(report.timing.batches, 3);
    assert_eq!(report.raw.len(), images.len());
    for (i, img) in images.iter().enumerate() {
        let single = det.run(std::slice::from_ref(img), true).expect("single-frame call");
        assert_eq!(single.timing.batches, 1);
        assert_eq!(ok(&report.frames[i]), ok(&single.frames[0]), "frame {i}");
        assert!(
            report.raw[i].frame == i
                && report.raw[i].loc == single.raw[0].loc
                && report.raw[i].conf == single.raw[0].conf
        );
    }
}

#[test]
fn invalid_options_are_typed_errors() {
    let mk = |opts| Detector::from_bytes(ctx(), good_bytes().to_vec(), NAME, opts).map(|_| ());
    let cases: Vec<(&str, DetectorOptions)> = vec![
        ("max_batch", DetectorOptions { max_batch: 0, ..Default::default() }),
        ("gate_threshold", DetectorOptions { gate_threshold: Some(f32::NAN), ..Default::default() }),
        ("gate_threshold", DetectorOptions { gate_threshold: Some(1.5), ..Default::default() }),
        ("nms_iou", {
            let mut o = DetectorOptions::default();
            o.postprocess.nms_iou = -0.1;
            o
        }),
        ("score_threshold", {
            let mut o = DetectorOptions::default();
            o.postprocess.score_threshold = f32::INFINITY;
            o
        }),
    ];
    for (want, opts) in cases {
        match mk(opts) {
            Err(Error::InvalidOption { option, .. }) => assert_eq!(option, want),
            other => panic!("{want}: {other:?}"),
        }
    }
}

// ---- GPU ------------------------------------------------------------------------------------

#[test]
fn no_matching_adapter_says_how_to_install_lavapipe() {
    let opts = GpuOptions { adapter_name: Some("no-such-adapter-7f3a9c".into()), ..GpuOptions::default() };
    let e = GpuContext::with_options(&opts).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, Error::NoAdapter { .. }), "{e:?}");
    assert!(msg.contains("no-such-adapter-7f3a9c"), "{msg}");
    assert!(msg.contains("mesa-vulkan-drivers") && msg.contains("lavapipe"), "{msg}");
    // No backend at all.
    let opts = GpuOptions { backends: wgpu::Backends::empty(), ..GpuOptions::default() };
    assert!(matches!(GpuContext::with_options(&opts), Err(Error::NoAdapter { .. })));
}

/// A lost device fails the call with an error the caller can act on (no panic, no hang);
/// a new context and detector then work and give the same results as before.
#[test]
fn lost_device_is_an_error_and_a_new_detector_works() {
    let img = [fixture_image("rgb_300x300.png")];
    let opts = || DetectorOptions { gate: GateMode::Ungated, ..Default::default() };
    let own = GpuContext::new().expect("a second context on the same adapter");
    let det = Detector::from_bytes(own.clone(), good_bytes().to_vec(), NAME, opts()).unwrap();
    let before = det.detect(&img).expect("works before the loss");
    own.destroy_for_test();
    let e = det.detect(&img).expect_err("a destroyed device cannot run");
    eprintln!("after destroy: {e}");
    assert!(e.is_device_lost(), "the error says the device is lost: {e:?}");
    // Again, and a new detector on the dead context: errors, not panics.
    assert!(det.detect(&img).is_err());
    match Detector::from_bytes(own.clone(), good_bytes().to_vec(), NAME, opts()) {
        Err(e) => assert!(e.is_device_lost(), "{e:?}"),
        Ok(_) => panic!("a detector on a destroyed device"),
    }
    drop(det);
    let fresh = GpuContext::new().expect("a fresh context");
    let det = Detector::from_bytes(fresh, good_bytes().to_vec(), NAME, opts()).unwrap();
    let after = det.detect(&img).expect("a new detector works");
    assert_eq!(ok(&after[0]), ok(&before[0]));
}

// ---- threads --------------------------------------------------------------------------------

#[test]
fn detector_and_context_are_send_and_sync() {
    fn both<T: Send + Sync>() {}
    both::<Detector>();
    both::<GpuContext>();
    both::<Arc<GpuContext>>();
    both::<Error>();
}

/// `detect` takes `&self`: threads share one detector (calls run one at a time) and get
/// exactly the results a single thread gets.
#[test]
fn one_detector_from_several_threads_matches_single_threaded() {
    let images = fixture_images();
    let picks = [1usize, 3, 4];
    let det = ungated(6);
    let alone: Vec<Frame> =
        picks.iter().map(|&i| det.detect(&images[i..i + 1]).unwrap()[0].as_ref().unwrap().clone()).collect();
    let det = Arc::new(det);
    let threaded: Vec<Frame> = std::thread::scope(|s| {
        let hs: Vec<_> = picks
            .iter()
            .map(|&i| {
                let (det, img) = (det.clone(), &images[i]);
                s.spawn(move || det.detect(std::slice::from_ref(img)).unwrap().remove(0).unwrap())
            })
            .collect();
        hs.into_iter().map(|h| h.join().expect("thread")).collect()
    });
    assert_eq!(threaded, alone);
}

/// Several detectors (different weights and options) on one context, run from their own
/// threads at once, give what each gives alone.
#[test]
fn several_detectors_on_one_context_run_concurrently() {
    let images = fixture_images();
    let b0 = ungated(6);
    let c3 = Detector::from_bytes(
        ctx(),
        common::synth_weights("efficientnet_b0_c3w64"),
        "c3w64",
        DetectorOptions { gate: GateMode::Ungated, max_batch: 3, ..Default::default() },
    )
    .unwrap();
    let (a, b) = (&images[0..2], &images[2..3]);
    let alone = (b0.detect(a).unwrap(), c3.detect(b).unwrap());
    let together = std::thread::scope(|s| {
        let ha = s.spawn(|| b0.detect(a).unwrap());
        let hb = s.spawn(|| c3.detect(b).unwrap());
        (ha.join().unwrap(), hb.join().unwrap())
    });
    let frames = |v: &[gated_ssd::Result<Frame>]| v.iter().map(|f| ok(f).clone()).collect::<Vec<_>>();
    assert_eq!(frames(&together.0), frames(&alone.0));
    assert_eq!(frames(&together.1), frames(&alone.1));
    assert_eq!(c3.classes().len(), 3);
}

/// f16 storage asked for on a device without `shader-f16` (here: a context that does not
/// request it) falls back to f32 storage, says so, and gives the f32 results.
#[test]
fn f16_storage_falls_back_to_f32_without_shader_f16() {
    let plain = GpuContext::with_options(&GpuOptions { want_f16: false, ..GpuOptions::default() }).expect("context");
    assert!(!plain.report().f16, "a context that does not request shader-f16 must not report it");
    let bytes = common::synth_weights("efficientnet_lite0");
    let opts = |f16| DetectorOptions { gate: GateMode::Ungated, f16_storage: Some(f16), ..Default::default() };
    let asked = Detector::from_bytes(plain.clone(), bytes.clone(), "synth", opts(true)).expect("builds");
    let f32_det = Detector::from_bytes(plain, bytes, "synth", opts(false)).expect("builds");
    assert_eq!(asked.plan_stats().maps, gated_ssd::kernels::Dtype::F32);
    assert!(asked.plan_stats().f16_requested);
    let img = image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(160, 120, |x, y| {
        image::Rgb([(x * 3 % 256) as u8, (y * 5 % 256) as u8, ((x + y) % 256) as u8])
    }));
    let a = asked.detect(std::slice::from_ref(&img)).expect("runs");
    let b = f32_det.detect(std::slice::from_ref(&img)).expect("runs");
    assert_eq!(a[0].as_ref().expect("frame"), b[0].as_ref().expect("frame"));
}
