//! The command line as a new user meets it (issue 19, first hour): every
//! flag of `render` and `compare` says what it does, its default and its
//! allowed values; `render` says where it wrote the image; `compare`
//! without `--reference` uses the bundled reference when it holds and says
//! what it is doing, also off a terminal.

use crate::common::process::radiant;
use crate::common::server::temp_dir;

/// The option lines of a `--help`, joined with their continuation lines.
fn options(help: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut in_options = false;
    for line in help.lines() {
        if line.starts_with("Options:") {
            in_options = true;
            continue;
        }
        if !in_options || line.trim().is_empty() {
            continue;
        }
        if line.trim_start().starts_with('-') {
            out.push(line.trim().to_string());
        } else if let Some(last) = out.last_mut() {
            last.push(' ');
            last.push_str(line.trim());
        }
    }
    out
}

fn help(cmd: &str) -> String {
    let out = radiant().args([cmd, "--help"]).output().unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn every_flag_of_render_and_compare_says_what_it_does_and_its_default() {
    for cmd in ["render", "compare"] {
        let text = help(cmd);
        for (name, _) in radiant::scene::BUNDLED {
            assert!(text.contains(name), "{cmd} --help lists {name}");
        }
        let opts = options(&text);
        assert!(opts.len() > 10, "{cmd}: {opts:?}");
        for o in &opts {
            let (flag, rest) = o.split_once("  ").unwrap_or((o, ""));
            assert!(!rest.trim().is_empty(), "{cmd} {flag} has no description");
            if flag.starts_with("-h") {
                continue;
            }
            let takes_value = flag.contains('<');
            let required = flag.contains("--output");
            if takes_value && !required {
                assert!(
                    rest.contains("[default:"),
                    "{cmd} {flag}: no default in {rest:?}"
                );
            }
            if flag.contains("--strategy") || flag.contains("--sampler") {
                assert!(
                    rest.contains("[possible values:"),
                    "{cmd} {flag}: no allowed values in {rest:?}"
                );
            }
        }
    }
}

#[test]
fn render_says_where_it_wrote_the_image() {
    let dir = temp_dir("cli-render");
    let png = dir.join("box.png");
    let out = radiant()
        .args([
            "render",
            "cornell-box",
            "--spp",
            "1",
            "--resolution",
            "8x8",
            "-o",
        ])
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(&format!("wrote {}", png.display())) && text.contains("8×8"),
        "{text}"
    );
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--variance` writes where the noise is: the per-pixel variance of the
/// mean, as an EXR of the image's size; and with the direct control
/// variate and direct light only, the back wall in full view of the lamp
/// has none but the light's change across the pixel's footprint.
#[test]
fn render_writes_the_variance_image() {
    let dir = temp_dir("cli-variance");
    let var = |cv: &str| {
        let path = dir.join(format!("var-{cv}.exr"));
        let out = radiant()
            .args([
                "render",
                "cornell-box",
                "--spp",
                "4",
                "--resolution",
                "32x32",
            ])
            .args([
                "--max-depth",
                "1",
                "--strategy",
                "light",
                "--control-variate",
                cv,
            ])
            .arg("-o")
            .arg(dir.join("box.png"))
            .arg("--variance")
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        radiant::image::read_exr(&path).unwrap()
    };
    let (plain, cv) = (var("none"), var("direct"));
    assert_eq!((plain.width, plain.height), (32, 32));
    assert!(plain
        .data
        .iter()
        .flatten()
        .all(|v| v.is_finite() && *v >= 0.0));
    // A pixel of the back wall, between the boxes' tops and the lamp.
    let wall = 10 * 32 + 16;
    assert!(plain.data[wall][0] > 0.0, "light sampling is noisy there");
    // What is left is the light's change across a pixel 1/32 of the image
    // wide (30 times less than light sampling's noise when measured).
    let (p, c) = (plain.data[wall][0], cv.data[wall][0]);
    assert!(
        c < 0.1 * p,
        "the control variate is exact there: {c} vs {p}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn compare_uses_the_bundled_reference_and_says_so_off_a_terminal() {
    let dir = temp_dir("cli-compare");
    let out = radiant()
        .args([
            "compare",
            "cornell-box",
            "--spp",
            "1",
            "--max-depth",
            "7",
            "--strategies",
            "mis",
            "--samplers",
            "independent,sobol",
            "--name",
            "t",
            "--cache-dir",
        ])
        .arg(dir.join("cache"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("using the bundled reference of cornell-box"),
        "{err}"
    );
    assert!(err.contains("comparing 4 combinations"), "{err}");
    assert!(
        err.contains("[4/4] mis+cv/sobol"),
        "progress lines off a terminal: {err}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("reference: the bundled reference of cornell-box"),
        "{stdout}"
    );
    // Nothing was rendered or cached for the reference.
    assert!(!dir.join("cache").exists());
    // Another depth: the bundled one does not hold, and it says what it does.
    let out = radiant()
        .args([
            "compare",
            "cornell-box",
            "--spp",
            "1",
            "--max-depth",
            "1",
            "--resolution",
            "8x8",
            "--reference-spp",
            "2",
            "--strategies",
            "mis",
            "--samplers",
            "independent",
            "--name",
            "u",
            "--cache-dir",
        ])
        .arg(dir.join("cache"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("rendering a reference first"), "{err}");
    assert!(err.contains("cached as"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
