//! Text helpers shared by the emitters: guarded blocks, the activation function, the storage
//! aliases and their typed loads and stores.

use super::MAX_RM;

/// The first line of every emitted kernel (for whoever reads one in a driver's dump).
pub(super) const HEADER: &str = "// Written by the emitter in src/kernels/wgsl/ when its pipeline was first needed.\n";

pub(super) const STORAGE_NOTE: &str =
    "// Storage types: XS of the activations read (x, res), YS of the output (y). The host
// rewrites these two lines to f16 (with `enable f16;`) for f16 storage; arithmetic is f32.
alias XS = f32;
alias YS = f32;
";

/// The packed kernels' storage aliases: unused by their bindings (u32 words), kept because f16
/// storage rewrites them in every activation kernel (`Shader::source_for`).
pub(super) const UNUSED_ALIASES: &str = "alias XS = f32;
alias YS = f32;
";

pub(super) const PACK_FNS: &str = "// Channels 0..3 and 4..7 of a word of 8 f16 values, and the word of two vec4s.
fn lo(v: vec4<u32>) -> vec4<f32> {
    return vec4<f32>(unpack2x16float(v.x), unpack2x16float(v.y));
}

fn hi(v: vec4<u32>) -> vec4<f32> {
    return vec4<f32>(unpack2x16float(v.z), unpack2x16float(v.w));
}

fn pack8(a: vec4<f32>, b: vec4<f32>) -> vec4<u32> {
    return vec4<u32>(pack2x16float(a.xy), pack2x16float(a.zw), pack2x16float(b.xy), pack2x16float(b.zw));
}
";

/// The components of a vec4, in the order of the k step's four weight rows.
pub(super) const XYZW: [&str; 4] = ["x", "y", "z", "w"];

/// The activation function of the `ACT` constant. The depthwise and fused kernels leave out the
/// sigmoid (no depthwise or fused layer uses one).
pub(super) fn act(sigmoid: bool) -> String {
    let mut s = String::from(
        "fn act(v: vec4<f32>) -> vec4<f32> {
    switch ACT {
        case 1u: { return max(v, vec4<f32>(0.0)); }
        case 2u: { return clamp(v, vec4<f32>(0.0), vec4<f32>(6.0)); }
        case 3u: { return v / (vec4<f32>(1.0) + exp(-v)); }
",
    );
    if sigmoid {
        s.push_str("        case 4u: { return vec4<f32>(1.0) / (vec4<f32>(1.0) + exp(-v)); }\n");
    }
    s.push_str("        default: { return v; }\n    }\n}\n");
    s
}

/// Rows 0 and 1 always run (RM is 2, 4 or 8); the rest behind `RM > r`.
pub(super) fn guard_r(r: usize) -> Option<String> {
    debug_assert!(r < MAX_RM as usize);
    (r >= 2).then(|| format!("RM > {r}u"))
}

/// Column 0 always runs; the rest behind `CN > c`.
pub(super) fn guard_c(c: usize) -> Option<String> {
    (c >= 1).then(|| format!("CN > {c}u"))
}

/// `lines` in their own block (so their `let`s do not collide), behind `if (cond)`.
pub(super) fn wrap(cond: Option<String>, lines: Vec<String>, indent: usize) -> Vec<String> {
    let pad = " ".repeat(indent);
    let head = match cond {
        Some(c) => format!("if ({c}) {{"),
        None => "{".to_string(),
    };
    let mut out = Vec::with_capacity(lines.len() + 2);
    out.push(format!("{pad}{head}"));
    out.extend(lines.iter().map(|l| format!("{pad}    {l}")));
    out.push(format!("{pad}}}"));
    out
}

/// Every line prefixed with `n` spaces.
pub(super) fn indent(lines: Vec<String>, n: usize) -> Vec<String> {
    let pad = " ".repeat(n);
    lines.into_iter().map(|l| format!("{pad}{l}")).collect()
}

fn is_word(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
}

/// The first `pat` at or after `from` that starts a word (`pat` starts with a word character).
fn find_word(code: &str, pat: &str, from: usize) -> Option<usize> {
    let mut at = from;
    loop {
        let m = at + code.get(at..)?.find(pat)?;
        if m == 0 || !is_word(code.as_bytes()[m - 1]) {
            return Some(m);
        }
        at = m + 1;
    }
}

/// `code` with every `pat` that starts a word replaced by `rep`.
pub(super) fn replace_word(code: &str, pat: &str, rep: &str) -> String {
    let mut out = String::with_capacity(code.len());
    let mut i = 0;
    while let Some(m) = find_word(code, pat, i) {
        out.push_str(&code[i..m]);
        out.push_str(rep);
        i = m + pat.len();
    }
    out.push_str(&code[i..]);
    out
}

/// `name[...]` -> `vec4<f32>(name[...])`, brackets balanced.
fn wrap_loads(code: &str, name: &str) -> String {
    let pat = format!("{name}[");
    let bytes = code.as_bytes();
    let mut out = String::with_capacity(code.len());
    let mut i = 0;
    while let Some(m) = find_word(code, &pat, i) {
        let (mut j, mut depth) = (m + pat.len(), 1);
        while depth > 0 && j < bytes.len() {
            depth += match bytes[j] {
                b'[' => 1,
                b']' => -1,
                _ => 0,
            };
            j += 1;
        }
        out.push_str(&code[i..m]);
        out.push_str("vec4<f32>(");
        out.push_str(&code[m..j]);
        out.push(')');
        i = j;
    }
    out.push_str(&code[i..]);
    out
}

/// A store `y[...] = value;` with the value converted to the output's storage type.
fn typed_store(code: &str, vec: bool) -> Option<String> {
    let body = code.trim_start();
    if !body.starts_with("y[") {
        return None;
    }
    let semi = code.rfind(';')?;
    let tail = &code[semi + 1..];
    let eq = code[..semi].rfind("] = ")?;
    if !tail.chars().all(char::is_whitespace) || eq < code.len() - body.len() + 2 {
        return None;
    }
    let ty = if vec { "vec4<YS>" } else { "YS" };
    Some(format!("{}{ty}({});{tail}", &code[..eq + 4], &code[eq + 4..semi]))
}

/// Give a kernel storage-typed activations: x/res/y bindings take XS/YS, loads convert to f32,
/// stores convert to YS. Comments are left alone; applied once to every emitted activation
/// kernel except the packed ones (their loads and stores are u32 words).
pub(super) fn typed_storage(text: &str) -> String {
    let vec = text.contains("y: array<vec4<");
    let mut out: Vec<String> = Vec::new();
    let mut noted = false;
    for line in text.split('\n') {
        let (code, comment) = line.split_at(line.find("//").unwrap_or(line.len()));
        if !noted && code.starts_with("override ") {
            out.extend(STORAGE_NOTE.trim_end_matches('\n').split('\n').map(String::from));
            out.push(String::new());
            noted = true;
        }
        let code = if code.contains("var<storage") {
            let c = replace_word(code, "x: array<vec4<f32>>", "x: array<vec4<XS>>");
            let c = replace_word(&c, "res: array<vec4<f32>>", "res: array<vec4<XS>>");
            c.replace("y: array<vec4<f32>>", "y: array<vec4<YS>>").replace("y: array<f32>", "y: array<YS>")
        } else {
            let c = typed_store(code, vec).unwrap_or_else(|| code.to_string());
            wrap_loads(&wrap_loads(&c, "x"), "res")
        };
        out.push(code + comment);
    }
    out.join("\n")
}
