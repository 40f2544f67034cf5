//! A pipeline.toml is input from outside the process: no edit of a valid
//! file may make the parser or the validator panic, and every error names
//! the file.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};

fn sources() -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut paths: Vec<PathBuf> = std::fs::read_dir(root.join("tests/cases"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("valid-")
        })
        .collect();
    paths.push(root.join("../../pipeline.toml"));
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let t = std::fs::read_to_string(&p).unwrap();
            (p, t)
        })
        .collect()
}

/// Values that have broken parsers: extremes, wrong types, odd strings.
const VALUES: &[&str] = &[
    "0",
    "-1",
    "1",
    "4294967296",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-0.0",
    "\"\"",
    "\"x\"",
    "\"/\"",
    "\"a/b/c\"",
    "\"../../../etc/passwd\"",
    "[]",
    "[0]",
    "[-1, 99999]",
    "{}",
    "true",
];

fn mutate(text: &str, rng: &mut impl Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..rng.random_range(1..=3) {
        let i = rng.random_range(0..lines.len());
        match rng.random_range(0..5) {
            // A value replaced (the text after the first `=` or a number).
            0 | 1 => {
                let line = &lines[i];
                let v = VALUES[rng.random_range(0..VALUES.len())];
                if let Some(at) = line.find(" = ") {
                    lines[i] = format!("{} = {v}", &line[..at]);
                } else if let Some(at) = line.find(char::is_numeric) {
                    let end = line[at..]
                        .find(|c: char| !c.is_ascii_alphanumeric() && c != '.')
                        .map_or(line.len(), |e| at + e);
                    lines[i] = format!("{}{v}{}", &line[..at], &line[end..]);
                }
            }
            // A line gone, or twice.
            2 => {
                lines.remove(i);
                if lines.is_empty() {
                    lines.push(String::new());
                }
            }
            3 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            // A byte of the line replaced.
            _ => {
                let mut b = lines[i].clone().into_bytes();
                if !b.is_empty() {
                    let at = rng.random_range(0..b.len());
                    b[at] = b"=[]{}\",.#x0 \t"[rng.random_range(0..13)];
                }
                lines[i] = String::from_utf8_lossy(&b).into_owned();
            }
        }
    }
    lines.join("\n")
}

#[test]
fn edits_of_valid_pipelines_never_panic_and_errors_name_the_file() {
    let rounds: usize = std::env::var("RIGCAL_FUZZ_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3000);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let sources = sources();
    let (mut ok, mut failed) = (0, 0);
    for round in 0..rounds {
        let (path, text) = &sources[round % sources.len()];
        let edited = mutate(text, &mut rng);
        let name = PathBuf::from(format!("edited-{round}.toml"));
        match rigcal_pipeline::parse(&edited, &name) {
            Ok(_) => ok += 1,
            Err(e) => {
                failed += 1;
                let msg = e.to_string();
                assert!(
                    msg.contains(&name.display().to_string()),
                    "an edit of {} gave an error that does not name the file: {msg}\n---\n{edited}",
                    path.display()
                );
            }
        }
    }
    assert!(ok > 50 && failed > 50, "ok {ok}, failed {failed}");
}
