//! A small argument parser: `--flag`, `--key value`, `--key=value`, positionals. Unknown flags
//! and missing or malformed values are errors naming the flag.

use std::collections::BTreeMap;

pub struct Args {
    values: BTreeMap<String, Vec<String>>,
    flags: Vec<String>,
    pub positional: Vec<String>,
}

impl Args {
    /// `with_value`: options that take a value; `switches`: options that do not.
    pub fn parse(argv: &[String], with_value: &[&str], switches: &[&str]) -> Result<Self, String> {
        let mut a = Args { values: BTreeMap::new(), flags: Vec::new(), positional: Vec::new() };
        let mut it = argv.iter();
        while let Some(arg) = it.next() {
            if arg == "--" {
                a.positional.extend(it.by_ref().cloned());
                break;
            }
            if let Some(name) = arg.strip_prefix("--") {
                let (name, inline) = match name.split_once('=') {
                    Some((n, v)) => (n, Some(v.to_string())),
                    None => (name, None),
                };
                if with_value.contains(&name) {
                    let v = match inline {
                        Some(v) => v,
                        None => it.next().cloned().ok_or_else(|| format!("--{name} needs a value"))?,
                    };
                    a.values.entry(name.to_string()).or_default().push(v);
                } else if switches.contains(&name) && inline.is_none() {
                    a.flags.push(name.to_string());
                } else {
                    return Err(format!("unknown option --{name}"));
                }
            } else {
                a.positional.push(arg.clone());
            }
        }
        Ok(a)
    }

    pub fn flag(&self, name: &str) -> bool {
        self.flags.iter().any(|f| f == name)
    }

    pub fn value(&self, name: &str) -> Option<&str> {
        self.values.get(name).and_then(|v| v.last()).map(|s| s.as_str())
    }

    pub fn parsed<T: std::str::FromStr>(&self, name: &str) -> Result<Option<T>, String> {
        match self.value(name) {
            None => Ok(None),
            Some(v) => v.parse().map(Some).map_err(|_| format!("--{name}: cannot parse {v:?}")),
        }
    }
}
