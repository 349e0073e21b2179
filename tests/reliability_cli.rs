//! The command line meets broken files (issue 7): corrupt weights and broken images are fed to
//! `gated-ssd detect --weights W --json - IMG...` beside good ones. Exit status 1 when some
//! image failed, 2 on a weights, GPU or usage error; always a message naming the file; never
//! "panicked"; every good image's result present, and the same as without the broken ones.
//!
//! It also meets new users: `-h`, `--version`, a mistyped option (a suggestion), shell
//! completions, weights found without `--weights` (environment, beside the executable), the
//! score threshold the weights recommend, and a corrupt pipeline cache file (ignored, results
//! unchanged).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_gated-ssd");

/// `target/tmp/reliability_cli`, rebuilt once per run of this test binary.
fn dir() -> &'static Path {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| {
        let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("reliability_cli");
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

fn write(name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir().join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn good_weights() -> &'static Path {
    static W: OnceLock<PathBuf> = OnceLock::new();
    W.get_or_init(|| write("good.safetensors", &common::synth_weights("efficientnet_b0")))
}

fn fixture(name: &str) -> PathBuf {
    common::fixtures().join("images").join(name)
}

fn run(args: &[&Path], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.args(args);
    // The pipeline cache of these runs stays in the test's folder, not the user's.
    cmd.env("GATED_SSD_CACHE_DIR", dir().join("cache"));
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().expect("run gated-ssd");
    let (so, se) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(!so.contains("panicked") && !se.contains("panicked"), "a panic:\nstdout:\n{so}\nstderr:\n{se}");
    assert!(out.status.code().is_some(), "killed by a signal: {:?}\nstderr:\n{se}", out.status);
    out
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn detect(weights: &Path, images: &[PathBuf], env: &[(&str, &str)]) -> Output {
    let mut args: Vec<&Path> =
        vec![Path::new("detect"), Path::new("--weights"), weights, Path::new("--json"), Path::new("-")];
    args.extend(images.iter().map(|p| p.as_path()));
    run(&args, env)
}

fn json(o: &Output) -> Vec<Value> {
    let v: Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{}", String::from_utf8_lossy(&o.stdout)));
    v["images"].as_array().expect("images array").clone()
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
}

/// A well-formed PNG header claiming `w`x`h` RGB8 (30 GB for 100000x100000), a few bytes of
/// data and IEND: the decoder must refuse it by its limits, not try to allocate it.
fn png_claiming(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(&mut out, b"IEND", &[]);
    out
}

fn encode(img: &image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, format).expect("encode");
    out.into_inner()
}

struct Case {
    path: PathBuf,
    good: bool,
    /// Width and height a good image must report.
    size: (u32, u32),
}

/// Good images in every colour type and size that decodes, and broken ones of every kind.
fn image_cases() -> Vec<Case> {
    let rgb = common::load_image(&fixture("rgb_640x480.png"));
    let png = std::fs::read(fixture("rgb_300x300.png")).unwrap();
    let mut corrupt_png = png.clone();
    let mid = corrupt_png.len() / 2;
    for b in &mut corrupt_png[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let jpeg = encode(&rgb, image::ImageFormat::Jpeg);
    let mut corrupt_jpeg = jpeg[..2].to_vec();
    corrupt_jpeg.extend((0..4000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
    let big = image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(4000, 3000, |x, y| {
        image::Rgb([(x / 16) as u8, (y / 12) as u8, ((x ^ y) & 0xff) as u8])
    }));
    let good = |path: PathBuf, size| Case { path, good: true, size };
    let bad = |name: &str, bytes: &[u8]| Case { path: write(name, bytes), good: false, size: (0, 0) };
    vec![
        good(fixture("rgb_300x300.png"), (300, 300)),
        bad("truncated.png", &png[..png.len() / 2]),
        good(fixture("gray_64x48.png"), (64, 48)),
        bad("corrupt.png", &corrupt_png),
        good(write("rgb16.png", &encode(&rgb.to_rgb16().into(), image::ImageFormat::Png)), (640, 480)),
        bad("not-an-image.png", b"this is a text file, not a PNG\n"),
        good(write("gray-alpha.png", &encode(&rgb.to_luma_alpha8().into(), image::ImageFormat::Png)), (640, 480)),
        bad("empty.jpg", b""),
        good(fixture("rgba_120x90.png"), (120, 90)),
        bad("corrupt.jpg", &corrupt_jpeg),
        good(write("one-pixel.png", &encode(&rgb.crop_imm(5, 5, 1, 1), image::ImageFormat::Png)), (1, 1)),
        bad("huge-claim.png", &png_claiming(100_000, 100_000)),
        good(write("large-4000x3000.jpg", &encode(&big, image::ImageFormat::Jpeg)), (4000, 3000)),
        Case { path: dir().join("does-not-exist.png"), good: false, size: (0, 0) },
        good(write("photo.jpg", &jpeg), (640, 480)),
    ]
}

#[test]
fn broken_images_fail_alone_and_every_good_result_is_kept() {
    let cases = image_cases();
    let paths: Vec<PathBuf> = cases.iter().map(|c| c.path.clone()).collect();
    let out = detect(good_weights(), &paths, &[]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "exit status 1 when some image failed\n{err}");
    // More images than one batch, stderr not a terminal: no progress bar drawn into the log.
    assert!(!err.contains('\r') && !err.contains('\u{1b}'), "a progress bar in a log:\n{err:?}");
    let images = json(&out);
    assert_eq!(images.len(), cases.len(), "one entry per input, in order");
    let failed = cases.iter().filter(|c| !c.good).count();
    assert!(err.contains(&format!("{failed} of {} images failed", cases.len())), "{err}");
    for (c, j) in cases.iter().zip(&images) {
        let shown = c.path.display().to_string();
        assert_eq!(j["path"], Value::String(shown.clone()));
        if c.good {
            assert!(j.get("error").is_none(), "{shown} failed: {}", j["error"]);
            assert_eq!(
                (j["width"].as_u64(), j["height"].as_u64()),
                (Some(c.size.0 as u64), Some(c.size.1 as u64)),
                "{shown}"
            );
            assert!(j["gate_prob"].as_f64().is_some_and(|p| (0.0..=1.0).contains(&p)), "{shown}: {}", j["gate_prob"]);
            assert!(j["detections"].is_array());
        } else {
            let e = j["error"].as_str().unwrap_or_else(|| panic!("{shown} did not fail: {j}"));
            assert!(e.contains(&shown), "the error names the file: {e}");
            assert!(err.contains(&format!("error: image {shown}: ")), "stderr reports {shown}:\n{err}");
            assert_eq!(j["detections"], Value::Array(vec![]));
        }
    }
    let huge = images.iter().find(|j| j["path"].as_str().unwrap().ends_with("huge-claim.png")).unwrap();
    assert!(
        huge["error"].as_str().unwrap().to_lowercase().contains("limit"),
        "refused by its limits: {}",
        huge["error"]
    );

    // The good images alone give exactly the same results: nothing lost or shifted.
    let good: Vec<PathBuf> = cases.iter().filter(|c| c.good).map(|c| c.path.clone()).collect();
    let alone = detect(good_weights(), &good, &[]);
    assert_eq!(alone.status.code(), Some(0), "{}", stderr(&alone));
    let alone = json(&alone);
    let mixed: Vec<&Value> = cases.iter().zip(&images).filter(|(c, _)| c.good).map(|(_, j)| j).collect();
    assert_eq!(mixed.len(), alone.len());
    for (m, a) in mixed.iter().zip(&alone) {
        assert_eq!(*m, a, "{}: result differs when broken images are beside it", a["path"]);
    }
}

/// A truncated JPEG may be decoded leniently (the missing part gray) or refused; either way it
/// is reported, the run goes on, and the good image is processed.
#[test]
fn truncated_jpeg_is_decoded_or_refused_alone() {
    let rgb = common::load_image(&fixture("rgb_640x480.png"));
    let jpeg = encode(&rgb, image::ImageFormat::Jpeg);
    let cut = write("truncated.jpg", &jpeg[..jpeg.len() / 3]);
    let out = detect(good_weights(), &[cut.clone(), fixture("rgb_300x300.png")], &[]);
    let images = json(&out);
    assert_eq!(images.len(), 2);
    match images[0].get("error") {
        Some(e) => {
            assert_eq!(out.status.code(), Some(1));
            assert!(e.as_str().unwrap().contains(&cut.display().to_string()));
        }
        None => {
            assert_eq!(out.status.code(), Some(0));
            assert_eq!(images[0]["width"].as_u64(), Some(640));
        }
    }
    assert!(images[1].get("error").is_none() && images[1]["width"].as_u64() == Some(300));
}

/// Broken weights files: exit status 2, a message naming the file (and the tensor where
/// there is one), no panic, nothing on stdout.
#[test]
fn broken_weights_exit_2_naming_the_file_and_tensor() {
    let good = std::fs::read(good_weights()).unwrap();
    let header = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let (mut tensors, _) = common::synth_tensors("efficientnet_b0");
    let meta = [("arch", "efficientnet_b0"), ("classes", "background,person")];
    let nan_name = "backbone.features.6.0.block.3.0.weight";
    let t = tensors.iter_mut().find(|t| t.name == nan_name).unwrap();
    t.data[40..44].copy_from_slice(&f32::NAN.to_le_bytes());
    let nan = common::serialize(&tensors, &meta);
    let mut absurd = good[..64].to_vec();
    absurd[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    let mut corrupt = good.clone();
    corrupt[8 + header / 2..8 + header / 2 + 4].copy_from_slice(b"\"\"}{");
    let arch = {
        let (t, _) = common::synth_tensors("efficientnet_b0");
        common::serialize(&t, &[("arch", "yolo_v9"), ("classes", "background,person")])
    };
    let cases: Vec<(PathBuf, &str)> = vec![
        (dir().join("no-such-weights.safetensors"), "cannot read the file"),
        (
            write("weights-is-a-png.safetensors", &std::fs::read(fixture("gray_64x48.png")).unwrap()),
            "not a valid safetensors",
        ),
        (write("weights-truncated.safetensors", &good[..good.len() - 4096]), "not a valid safetensors"),
        (write("weights-corrupt-header.safetensors", &corrupt), "not a valid safetensors"),
        (write("weights-absurd-header.safetensors", &absurd), "not a valid safetensors"),
        (write("weights-nan.safetensors", &nan), nan_name),
        (write("weights-unknown-arch.safetensors", &arch), "unknown arch \"yolo_v9\""),
    ];
    let img = vec![fixture("rgb_300x300.png")];
    for (w, want) in &cases {
        let out = detect(w, &img, &[]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{}: exit status\n{err}", w.display());
        assert!(err.contains(&format!("error: weights {}: ", w.display())), "{}: names the file\n{err}", w.display());
        assert!(err.contains(want), "{}: says {want:?}\n{err}", w.display());
        assert!(out.stdout.is_empty(), "no partial JSON on a weights error");
    }
}

#[test]
fn no_adapter_exits_2_with_the_install_hint() {
    let out = detect(good_weights(), &[fixture("rgb_300x300.png")], &[("GATED_SSD_ADAPTER", "no-such-adapter-7f3a9c")]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("no GPU adapter found") && err.contains("mesa-vulkan-drivers"), "{err}");
}

/// `detect` with `var=value` in the environment exits 2 with a message naming both.
fn bad_env_value_exits_2_naming_it(var: &str, value: &str) {
    let out = detect(good_weights(), &[fixture("rgb_300x300.png")], &[(var, value)]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(var) && err.contains(&format!("\"{value}\"")), "{err}");
}

#[test]
fn unknown_backend_name_exits_2_naming_it() {
    bad_env_value_exits_2_naming_it("GATED_SSD_BACKEND", "vulcan");
}

#[test]
fn malformed_f16_switch_exits_2_naming_it() {
    bad_env_value_exits_2_naming_it("GATED_SSD_F16", "maybe");
}

/// `--f16` and `GATED_SSD_F16=1` select the same f16 storage (or the same f32 fallback), and
/// `info` says which was used.
#[test]
fn f16_flag_and_environment_agree() {
    let img = [fixture("rgb_300x300.png")];
    let mut args: Vec<&Path> =
        vec![Path::new("detect"), Path::new("--f16"), Path::new("--weights"), good_weights(), Path::new("--json")];
    args.extend([Path::new("-"), img[0].as_path()]);
    let by_flag = run(&args, &[]);
    let by_env = detect(good_weights(), &img, &[("GATED_SSD_F16", "1")]);
    assert_eq!(by_flag.status.code(), Some(0), "{}", stderr(&by_flag));
    assert_eq!(json(&by_flag), json(&by_env), "--f16 and GATED_SSD_F16=1 differ");
    let info = run(&[Path::new("info"), Path::new("--f16"), Path::new("--weights"), good_weights()], &[]);
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(text.contains("feature maps: f16 storage") || text.contains("lacks shader-f16"), "{text}");
}

#[test]
fn usage_errors_exit_2() {
    for args in [
        vec!["detect"],
        vec!["detect", "--max-batch", "many", "x.png"],
        vec!["detect", "--no-gate", "--gate-threshold", "0.3", "x.png"],
        vec!["detect", "--bogus", "x.png"],
        vec!["frobnicate"],
    ] {
        let paths: Vec<&Path> = args.iter().map(Path::new).collect();
        let out = run(&paths, &[]);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).starts_with("error: "), "{args:?}: {}", stderr(&out));
    }
    // An option the detector refuses is a usage error too, not a panic.
    let out = run(
        &[
            Path::new("detect"),
            Path::new("--weights"),
            good_weights(),
            Path::new("--iou"),
            Path::new("7"),
            &fixture("rgb_300x300.png"),
        ],
        &[],
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("nms_iou"), "{}", stderr(&out));
}

/// `detect --sequence`: the default hold gate follows a raised gate threshold (a hold gate below
/// the threshold is refused, naming it), and the memory options need --sequence.
#[test]
fn sequence_hold_gate_follows_the_gate_threshold() {
    let seq = dir().join("seq");
    for (c, name) in ["shipped_cam0.png", "shipped_cam1.png"].iter().enumerate() {
        let d = seq.join(format!("cam{c}"));
        std::fs::create_dir_all(&d).unwrap();
        for k in 0..2 {
            std::fs::copy(fixture(name), d.join(format!("{k}.png"))).unwrap();
        }
    }
    let base = ["detect", "--json", "-", "--sequence", seq.to_str().unwrap(), "--gate-threshold", "0.8"];
    let with = |extra: &[&str]| {
        let mut a: Vec<&Path> = base.iter().map(Path::new).collect();
        a.extend([Path::new("--weights"), good_weights()]);
        a.extend(extra.iter().map(Path::new));
        run(&a, &[])
    };
    let out = with(&[]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let lines: Vec<Value> = stdout(&out).lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    assert_eq!(lines.len(), 4, "two cameras x two steps: {lines:?}");
    assert!(lines.iter().all(|l| l["reason"].is_string() && l["error"].is_null()), "{lines:?}");
    let out = with(&["--hold-gate", "0.5"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("hold_gate"), "{}", stderr(&out));
    for opt in [&["--hold", "3"][..], &["--hold-gate", "0.9"], &["--max-skip", "2"], &["--no-memory"]] {
        let mut a = vec!["detect"];
        a.extend(opt);
        a.push("x.png");
        let out = run_str(&a, &[]);
        assert_eq!(out.status.code(), Some(2), "{a:?}: {}", stderr(&out));
        assert!(stderr(&out).contains("--sequence"), "{a:?}: {}", stderr(&out));
    }
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn run_str(args: &[&str], env: &[(&str, &str)]) -> Output {
    let paths: Vec<&Path> = args.iter().map(Path::new).collect();
    run(&paths, env)
}

#[test]
fn help_version_typo_suggestion_and_completions() {
    for h in ["-h", "--help"] {
        let out = run_str(&[h], &[]);
        assert_eq!(out.status.code(), Some(0), "{h}: {}", stderr(&out));
        let text = stdout(&out);
        assert!(text.contains("Usage: gated-ssd <COMMAND>") && text.contains("detect"), "{h}:\n{text}");
        assert!(text.contains("GATED_SSD_WEIGHTS"), "{h} documents the weights rule:\n{text}");
    }
    let out = run_str(&["detect", "-h"], &[]);
    assert_eq!(out.status.code(), Some(0));
    assert!(stdout(&out).contains("--score-threshold <S>"), "{}", stdout(&out));
    let out = run_str(&["--version"], &[]);
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(stdout(&out).trim(), format!("gated-ssd {}", env!("CARGO_PKG_VERSION")));

    let out = run_str(&["detect", "--weigths", "x", "a.png"], &[]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.starts_with("error: ") && err.contains("'--weigths'"), "{err}");
    assert!(err.contains("a similar argument exists: '--weights'"), "suggests --weights:\n{err}");
    let out = run_str(&["detcet"], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("'detect'"), "suggests the subcommand:\n{}", stderr(&out));

    for shell in ["bash", "zsh", "fish"] {
        let out = run_str(&["completions", shell], &[]);
        assert_eq!(out.status.code(), Some(0), "{shell}: {}", stderr(&out));
        let text = stdout(&out);
        assert!(text.contains("score-threshold") && text.contains("gate-threshold"), "{shell}:\n{text}");
    }
    assert_eq!(run_str(&["completions", "tcsh"], &[]).status.code(), Some(2));
}

fn json_doc(o: &Output) -> Value {
    assert_eq!(o.status.code(), Some(0), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", stdout(o)))
}

/// Without `--weights`: `GATED_SSD_WEIGHTS` is used as given, and a copy of the binary finds
/// `../share/gated-ssd/person.safetensors` beside itself, run from another folder.
#[test]
fn weights_are_found_from_the_environment_and_beside_the_executable() {
    let img = fixture("rgb_300x300.png");
    let explicit = json(&detect(good_weights(), std::slice::from_ref(&img), &[]));
    let w = good_weights().to_str().unwrap();
    let by_env = run_str(&["detect", "--json", "-", img.to_str().unwrap()], &[("GATED_SSD_WEIGHTS", w)]);
    assert_eq!(json(&by_env), explicit, "GATED_SSD_WEIGHTS gives the same result as --weights");
    let missing = dir().join("env-missing.safetensors");
    let out = run_str(&["detect", img.to_str().unwrap()], &[("GATED_SSD_WEIGHTS", missing.to_str().unwrap())]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains(&format!("error: weights {}: cannot read", missing.display())), "{}", stderr(&out));

    let prefix = dir().join("prefix");
    std::fs::create_dir_all(prefix.join("bin")).unwrap();
    std::fs::create_dir_all(prefix.join("share/gated-ssd")).unwrap();
    let exe = prefix.join("bin/gated-ssd");
    std::fs::copy(BIN, &exe).unwrap();
    std::fs::copy(good_weights(), prefix.join("share/gated-ssd/person.safetensors")).unwrap();
    let elsewhere = dir().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let out = Command::new(&exe)
        .args(["detect", "--json", "-"])
        .arg(&img)
        .current_dir(&elsewhere)
        .env_remove("GATED_SSD_WEIGHTS")
        .output()
        .unwrap();
    assert_eq!(json(&out), explicit, "the installed copy uses the weights beside it:\n{}", stderr(&out));
}

/// `detect` uses the weights' recommended `score_threshold` unless told otherwise, says which,
/// and keeps exactly the detections of the 0.01 run that score above it.
#[test]
fn score_threshold_defaults_to_the_weights_recommendation() {
    let img = fixture("rgb_640x480.png");
    let args = |w: &Path, extra: &[&str]| {
        // Ungated: the random weights' gate may skip the frame.
        let mut a = vec!["detect", "--no-gate", "--json", "-"];
        a.extend(extra);
        a.extend(["--weights", w.to_str().unwrap(), img.to_str().unwrap()]);
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let go = |a: Vec<String>| run_str(&a.iter().map(String::as_str).collect::<Vec<_>>(), &[]);
    // No recommendation in the file: torchvision's 0.01, said on stderr and in the JSON.
    let plain = go(args(good_weights(), &[]));
    assert!(stderr(&plain).contains("score threshold 0.01 (torchvision's default"), "{}", stderr(&plain));
    let plain = json_doc(&plain);
    assert_eq!(plain["score_threshold"].as_f64(), Some(0.01f32 as f64));
    let dets = |v: &Value| v["images"][0]["detections"].as_array().unwrap().clone();
    // A recommendation that splits this image's detections (random weights score high).
    let mut scores: Vec<f32> = dets(&plain).iter().map(|d| d["score"].as_f64().unwrap() as f32).collect();
    scores.sort_by(f32::total_cmp);
    scores.dedup();
    assert!(scores.len() >= 2, "detections with different scores: {scores:?}");
    let t = scores[scores.len() / 2 - 1];
    let (tensors, _) = common::synth_tensors("efficientnet_b0");
    let t_text = t.to_string();
    let meta = [("arch", "efficientnet_b0"), ("classes", "background,person"), ("score_threshold", t_text.as_str())];
    let rec = write("recommends-a-score.safetensors", &common::serialize(&tensors, &meta));
    let low = go(args(&rec, &["--score-threshold", "0.01"]));
    assert!(!stderr(&low).contains("score threshold"), "an explicit threshold needs no note");
    let low = json_doc(&low);
    assert_eq!(low["score_threshold_source"], "--score-threshold");
    assert_eq!(dets(&low), dets(&plain), "the metadata alone changes nothing when the option is given");
    let high = go(args(&rec, &[]));
    let note = format!("score threshold {t_text} (the weights' recommended score");
    assert!(stderr(&high).contains(&note), "{}", stderr(&high));
    let high = json_doc(&high);
    // The threshold in use is the metadata's value (as the loader reads it), and cuts there.
    let used = high["score_threshold"].as_f64().unwrap();
    assert!((used - t as f64).abs() < 1e-6, "used {used}, the file says {t_text}");
    let above: Vec<Value> = dets(&low).into_iter().filter(|d| d["score"].as_f64().unwrap() > used).collect();
    assert!(!above.is_empty() && above.len() < dets(&low).len(), "{t} splits the detections");
    assert_eq!(dets(&high), above, "the default keeps exactly the detections scoring above {t}");
}

/// The pipeline cache file: a garbage file, a damaged payload and a well-wrapped payload wgpu
/// cannot use are all ignored, and every run gives the result of a run without the cache.
#[test]
fn corrupt_pipeline_cache_is_ignored_and_results_are_unchanged() {
    let cache = dir().join("pipeline-cache");
    let img = [fixture("rgb_300x300.png")];
    let env = [("GATED_SSD_CACHE_DIR", cache.to_str().unwrap())];
    let baseline = json(&detect(good_weights(), &img, &[("GATED_SSD_PIPELINE_CACHE", "0")]));
    assert!(!cache.exists(), "GATED_SSD_PIPELINE_CACHE=0 writes nothing");
    assert_eq!(json(&detect(good_weights(), &img, &env)), baseline, "cold cache");
    let files: Vec<PathBuf> =
        std::fs::read_dir(&cache).map(|d| d.map(|e| e.unwrap().path()).collect()).unwrap_or_default();
    if !common::ctx().features().contains(wgpu::Features::PIPELINE_CACHE) {
        assert!(files.is_empty(), "no cache file where the adapter has no pipeline cache");
        eprintln!("note: this adapter has no PIPELINE_CACHE; only the off switch was checked");
        return;
    }
    assert_eq!(files.len(), 1, "one cache file for the adapter: {files:?}");
    let file = &files[0];
    let good = std::fs::read(file).unwrap();
    assert_eq!(&good[..8], b"GSSDPC01");
    let payload = &good[24..];
    let wrap = |p: &[u8]| {
        let mut v = b"GSSDPC01".to_vec();
        v.extend((p.len() as u64).to_le_bytes());
        v.extend(common::fnv1a64(p).to_le_bytes());
        v.extend(p);
        v
    };
    assert_eq!(wrap(payload), good, "the file is header + payload");
    let mut damaged = good.clone();
    let last = damaged.len() - 1;
    damaged[last] ^= 0x55;
    let junk: Vec<u8> = (0..payload.len().max(64) as u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 7) as u8).collect();
    for (name, bytes) in [("garbage", junk.clone()), ("damaged payload", damaged), ("foreign payload", wrap(&junk))] {
        std::fs::write(file, &bytes).unwrap();
        let out = detect(good_weights(), &img, &env);
        assert_eq!(json(&out), baseline, "{name}: results unchanged\n{}", stderr(&out));
        let now = std::fs::read(file).unwrap();
        assert!(now.len() >= 24 && wrap(&now[24..]) == now, "{name}: the file is rewritten whole and valid");
    }
}
