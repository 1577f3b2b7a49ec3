//! Environment maps end to end (docs/testing.md): a constant map is the
//! constant sky under every strategy × sampler; a map black but for a small
//! bright patch is a small distant light whose irradiance on a plane has a
//! closed form, which `light`, `mis` and `bsdf` all reach, also with the map
//! rotated; bad keys and bad files are errors with the JSON pointer of the
//! value; a map is shared, not copied, by scenes that use the same file;
//! and an uploaded map renders through the server.
//!
//! Pixels of a tiny-field-of-view camera are independent estimates of one
//! radiance, z-tested against the closed form with the threshold
//! Šidák-corrected over every z-test of this file.

use crate::common::server::{
    call, check_schema, config, get, get_json, post_json, spec, start, temp_dir, wait_job,
};
use crate::common::stats::{pixel_mean_se, Family};
use axum::body::Body;
use axum::http::{Request, StatusCode};
use radiant::render::light::Light;
use radiant::render::{self, NoObserver, PassOptions, SamplerKind, Settings, Snapshot, Strategy};
use radiant::scene::{self, BuildLimits, SceneErrorKind};
use serde_json::{json, Value};
use std::f64::consts::PI;
use std::path::Path;

/// Z-tests against closed forms in this file (for the Šidák correction):
/// 3 constant maps × 5 strategies × 5 samplers × 3 channels, and the
/// patches' 11 + 10 + 8, and the patch beside a disk light's 3.
const TESTS: usize = 225 + 32;

/// Writes a `w`×`h` EXR (f32) of `f(column, row from the top)`.
fn write_exr(dir: &Path, name: &str, w: u32, h: u32, f: impl Fn(u32, u32) -> [f32; 3]) {
    let data = (0..w * h).map(|k| f(k % w, k / w)).collect();
    let img = render::Image {
        width: w,
        height: h,
        data,
    };
    std::fs::write(dir.join(name), radiant::image::encode_exr(&img).unwrap()).unwrap();
}

fn write_hdr(dir: &Path, name: &str, w: u32, h: u32, c: [f32; 3]) {
    let px = vec![image::Rgb(c); (w * h) as usize];
    let mut out = Vec::new();
    image::codecs::hdr::HdrEncoder::new(&mut out)
        .encode(&px, w as usize, h as usize)
        .unwrap();
    std::fs::write(dir.join(name), out).unwrap();
}

fn build_in(dir: &Path, scene: &Value) -> Result<render::Scene, scene::SceneError> {
    let desc = scene::parse_value(scene)?;
    let imports = scene::import_files(&desc, &BuildLimits::with_assets(dir))?;
    scene::build_imported(&desc, imports)
}

fn render_in(dir: &Path, scene: &Value, settings: &Settings) -> (Snapshot, render::Progress) {
    let built = build_in(dir, scene).unwrap_or_else(|e| panic!("bad test scene: {e}"));
    let out = render::render(&built, settings, &PassOptions::default(), &mut NoObserver);
    (out.film.snapshot(), out.progress)
}

fn settings(strategy: Strategy, sampler: SamplerKind, spp: u32, max_depth: u32) -> Settings {
    Settings {
        spp: Some(spp),
        max_depth,
        rr_depth: None,
        strategy,
        sampler,
        seed: 5,
        ..Settings::default()
    }
}

/// A camera with a tiny field of view looking from `from` at `to`.
fn pinpoint(from: [f64; 3], to: [f64; 3]) -> Value {
    json!({"type": "perspective", "from": from, "to": to, "up": [0, 1, 0], "fov": 1e-4, "resolution": [16, 16]})
}

/// Collects z-scores of every channel of `s` against `want`.
fn z_channels(family: &mut Family, label: &str, s: &Snapshot, want: [f64; 3]) {
    for (k, w) in want.iter().enumerate() {
        let (mean, se) = pixel_mean_se(s, k);
        // Single precision where the estimate has no variance.
        let slack = 2e-5 * w.abs().max(1e-3);
        let d = (mean - w).abs();
        let zs = if d <= slack {
            0.0
        } else if se > 0.0 {
            (d - slack) / se
        } else {
            f64::INFINITY
        };
        family.add(format!("{label}, channel {k}: {mean:.6} vs {w:.6}"), zs);
    }
}

/// Judges `n` of the file's closed-form z-tests, gathered in `family`, at
/// the file's per-test threshold: Šidák over [`TESTS`] at family-wise 0.01
/// (Family corrects for its own size, so it gets the α that gives `n`
/// tests that threshold).
fn judge(family: &Family, n: usize) {
    assert_eq!(family.len(), n, "z-tests as counted in TESTS");
    let per = 1.0 - (1.0 - 0.01f64).powf(1.0 / TESTS as f64);
    eprintln!(
        "{n} z-tests, {:.1}% within the uncorrected 99% bound",
        100.0 * family.share_within_99()
    );
    family.assert_all(1.0 - (1.0 - per).powf(n as f64));
}

const SKY: [f32; 3] = [0.5, 0.25, 1.0];

#[test]
fn a_constant_map_is_the_constant_sky() {
    // A convex diffuse sphere of albedo ρ under a map of constant radiance
    // c (times scale s) reflects ρ·s·c, as under the constant sky: every
    // strategy × sampler, z-tested; BSDF and cosine sampling exactly (every
    // path escapes after one bounce into radiance s·c). Maps of 1×1, 7×3
    // (odd, EXR) and 64×32 (Radiance HDR: RGBE holds these values exactly).
    let dir = temp_dir("envmap-constant");
    write_exr(&dir, "one.exr", 1, 1, |_, _| SKY);
    write_exr(&dir, "odd.exr", 7, 3, |_, _| SKY);
    write_hdr(&dir, "wide.hdr", 64, 32, SKY);
    let rho = 0.6;
    let mut family = Family::new();
    for (file, scale) in [("one.exr", 1.0), ("odd.exr", 2.0), ("wide.hdr", 0.5)] {
        let scene = json!({
            "camera": pinpoint([0.3, 0.2, -4.0], [0.0, 0.0, 0.0]),
            "materials": {"m": {"type": "diffuse", "albedo": rho}},
            "shapes": [{"type": "sphere", "material": "m", "center": [0, 0, 0], "radius": 1}],
            "lights": [{"type": "environment", "file": file, "scale": scale,
                        "transform": [{"rotate": {"axis": [1, 1, 0], "angle": 30}}]}]
        });
        let want = SKY.map(|c| rho * scale * c as f64);
        for st in Strategy::ALL {
            for sa in SamplerKind::ALL {
                let (s, p) = render_in(&dir, &scene, &settings(st, sa, 32, 3));
                assert_eq!(p.nan_samples, 0);
                z_channels(&mut family, &format!("{file} {st:?} {sa:?}"), &s, want);
                if matches!(st, Strategy::Cosine | Strategy::Bsdf) {
                    for px in &s.mean.data {
                        for k in 0..3 {
                            let d = (px[k] as f64 - want[k]).abs();
                            assert!(d < 1e-6, "{file} {st:?} {sa:?}: {px:?} vs {want:?}");
                        }
                    }
                }
            }
        }
    }
    judge(&family, 225);

    // A scene that is not convex (a sphere on a floor, a cube) under the
    // map and under the constant sky: the same image, block by block.
    let objects = json!([
        {"type": "quad", "material": "m", "transform": [{"scale": 3}, {"rotate": {"axis": [1, 0, 0], "angle": -90}}]},
        {"type": "sphere", "material": "m", "center": [0, 1, 0], "radius": 1},
        {"type": "cube", "material": "m", "transform": [{"scale": 0.4}, {"translate": [1.6, 0.4, 0.5]}]}
    ]);
    let view = json!({"type": "perspective", "from": [0, 2.5, 5], "to": [0, 0.8, 0], "fov": 45, "resolution": [32, 32]});
    let map = json!({"camera": view, "materials": {"m": {"type": "diffuse", "albedo": 0.7}},
                     "shapes": objects, "lights": [{"type": "environment", "file": "odd.exr"}]});
    let mut sky = map.clone();
    sky["lights"] = json!([{"type": "environment", "radiance": SKY}]);
    let mut family = Family::new();
    for st in [Strategy::Bsdf, Strategy::Light, Strategy::Mis] {
        let set = settings(st, SamplerKind::Independent, 64, 4);
        let (a, _) = render_in(&dir, &map, &set);
        let (b, _) = render_in(&dir, &sky, &Settings { seed: 6, ..set });
        family.compare(&format!("{st:?}: map vs constant sky"), &a, &b, 8);
    }
    assert!(family.len() > 0 && family.skipped() == 0);
    family.assert_all(0.01);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A map black but for texels [i0, i1) × [j0, j1) of radiance `le`.
fn patch_map(
    dir: &Path,
    name: &str,
    (w, h): (u32, u32),
    (i0, i1, j0, j1): (u32, u32, u32, u32),
    le: f32,
) {
    write_exr(dir, name, w, h, |i, j| {
        if (i0..i1).contains(&i) && (j0..j1).contains(&j) {
            [le, le, le]
        } else {
            [0.0; 3]
        }
    });
}

/// A floor in y = 0 facing +Y (albedo ρ), seen at its origin by a
/// pinpoint camera, under an environment map `file` with `transform`.
fn floor_under(file: &str, rho: f64, transform: Option<Value>) -> Value {
    let mut env = json!({"type": "environment", "file": file});
    if let Some(t) = transform {
        env["transform"] = t;
    }
    json!({
        "camera": pinpoint([0.0, 2.0, 3.0], [0.0, 0.0, 0.0]),
        "materials": {"floor": {"type": "diffuse", "albedo": rho}},
        "shapes": [{"type": "quad", "material": "floor",
                    "transform": [{"scale": 10}, {"rotate": {"axis": [1, 0, 0], "angle": -90}}]}],
        "lights": [env]
    })
}

/// θ and φ of texel edges: row j starts at θ = πj/h, column i at φ = 2πi/w.
fn edges((w, h): (u32, u32), (i0, i1, j0, j1): (u32, u32, u32, u32)) -> (f64, f64, f64, f64) {
    (
        2.0 * PI * i0 as f64 / w as f64,
        2.0 * PI * i1 as f64 / w as f64,
        PI * j0 as f64 / h as f64,
        PI * j1 as f64 / h as f64,
    )
}

#[test]
fn a_small_bright_patch_is_a_small_distant_light() {
    // Irradiance on a plane facing +Y (the map's up) from a patch of
    // radiance L over θ ∈ [θ0, θ1], φ ∈ [φ0, φ1], above the horizon:
    // E = L ∫∫ cos θ sin θ dθ dφ = L (φ1 − φ0)(sin²θ1 − sin²θ0)/2, and the
    // floor's radiance is ρE/π.
    let dir = temp_dir("envmap-patch");
    let rho = 0.5;
    let mut family = Family::new();
    let closed = |size, patch, le: f64| {
        let (p0, p1, t0, t1) = edges(size, patch);
        rho / PI * le * (p1 - p0) * (t1.sin().powi(2) - t0.sin().powi(2)) / 2.0
    };

    // A tiny patch: one texel of 1024×512 (2·10⁻⁵ sr) at θ ≈ 35°, 10⁴
    // brighter than... nothing: the rest is black. Light sampling and MIS
    // find it every time; BSDF sampling would need 10⁷ samples per hit
    // rate of one in 10⁵ — left to the medium patch below.
    let (size, patch) = ((1024, 512), (300, 301, 100, 101));
    patch_map(&dir, "tiny.exr", size, patch, 1e4);
    let scene = floor_under("tiny.exr", rho, None);
    let want = closed(size, patch, 1e4);
    for st in [Strategy::Light, Strategy::Mis] {
        for sa in SamplerKind::ALL {
            let (s, p) = render_in(&dir, &scene, &settings(st, sa, 16, 1));
            assert_eq!(p.nan_samples, 0);
            // Grey: one channel is the test, the others the same numbers.
            let (m, se) = pixel_mean_se(&s, 0);
            family.add(
                format!("tiny patch {st:?} {sa:?}: {m:.6} vs {want:.6}"),
                (m - want) / se.max(1e-300),
            );
        }
    }
    // … and with more bounces nothing changes (a plane sees no other
    // surface), under MIS.
    let (s, _) = render_in(
        &dir,
        &scene,
        &settings(Strategy::Mis, SamplerKind::Sobol, 16, 4),
    );
    let (m, se) = pixel_mean_se(&s, 0);
    family.add(
        format!("tiny patch depth 4: {m:.6} vs {want:.6}"),
        (m - want) / se.max(1e-300),
    );

    // A medium patch (4×3 texels of 128×64, 5·10⁻³ sr at θ ≈ 40°) that
    // BSDF sampling finds once in 900 samples: every strategy converges to
    // the closed form, `bsdf` with 64× the samples.
    let (size, patch) = ((128, 64), (70, 74, 13, 16));
    patch_map(&dir, "medium.exr", size, patch, 100.0);
    let scene = floor_under("medium.exr", rho, None);
    let want = closed(size, patch, 100.0);
    for (st, sa, spp) in [
        (Strategy::Light, SamplerKind::Independent, 64),
        (Strategy::Light, SamplerKind::Sobol, 64),
        (Strategy::Mis, SamplerKind::Independent, 64),
        (Strategy::Mis, SamplerKind::Sobol, 64),
        (Strategy::Bsdf, SamplerKind::Independent, 4096),
        (Strategy::Bsdf, SamplerKind::Sobol, 4096),
        (Strategy::Cosine, SamplerKind::Independent, 4096),
        (Strategy::Uniform, SamplerKind::Independent, 4096),
        (Strategy::Mis, SamplerKind::Halton, 64),
        (Strategy::Mis, SamplerKind::Stratified, 64),
    ] {
        let (s, p) = render_in(&dir, &scene, &settings(st, sa, spp, 1));
        assert_eq!(p.nan_samples, 0);
        let (m, se) = pixel_mean_se(&s, 0);
        family.add(
            format!("medium patch {st:?} {sa:?}: {m:.6} vs {want:.6}"),
            (m - want) / se.max(1e-300),
        );
    }

    // Rotated 90° about +Z, the patch (now just above the horizon at +X,
    // φ ∈ [π/2 − δ, π/2 + δ]) stands near the zenith: the map's direction
    // ω is seen at Rω, and (Rω)·Y = ω·X = sin θ sin φ, so
    // E = L [θ/2 − sin 2θ/4]θ0..θ1 [−cos φ]φ0..φ1.
    let (size, patch) = ((128, 64), (31, 33, 29, 32));
    patch_map(&dir, "equator.exr", size, patch, 100.0);
    let (p0, p1, t0, t1) = edges(size, patch);
    let s2 = |t: f64| t / 2.0 - (2.0 * t).sin() / 4.0;
    let want = rho / PI * 100.0 * (s2(t1) - s2(t0)) * (p0.cos() - p1.cos());
    let up = floor_under(
        "equator.exr",
        rho,
        Some(json!([{"rotate": {"axis": [0, 0, 1], "angle": 90}}])),
    );
    for (st, sa, spp) in [
        (Strategy::Light, SamplerKind::Independent, 64),
        (Strategy::Light, SamplerKind::Sobol, 64),
        (Strategy::Mis, SamplerKind::Independent, 64),
        (Strategy::Mis, SamplerKind::Sobol, 64),
        (Strategy::Bsdf, SamplerKind::Independent, 4096),
        (Strategy::Bsdf, SamplerKind::Sobol, 4096),
    ] {
        let (s, _) = render_in(&dir, &up, &settings(st, sa, spp, 1));
        let (m, se) = pixel_mean_se(&s, 0);
        family.add(
            format!("patch turned up {st:?} {sa:?}: {m:.6} vs {want:.6}"),
            (m - want) / se.max(1e-300),
        );
    }
    // The same as a 16-number matrix, rows of Rz(90°).
    let m16 = json!([0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    let up16 = floor_under("equator.exr", rho, Some(m16));
    for st in [Strategy::Light, Strategy::Mis] {
        let (s, _) = render_in(&dir, &up16, &settings(st, SamplerKind::Sobol, 64, 1));
        let (m, se) = pixel_mean_se(&s, 0);
        family.add(
            format!("patch turned up by a matrix {st:?}: {m:.6} vs {want:.6}"),
            (m - want) / se.max(1e-300),
        );
    }
    // Turned the other way it is under the floor: black, exactly.
    let down = floor_under(
        "equator.exr",
        rho,
        Some(json!([{"rotate": {"axis": [0, 0, 1], "angle": -90}}])),
    );
    for st in Strategy::ALL {
        let (s, _) = render_in(&dir, &down, &settings(st, SamplerKind::Independent, 64, 3));
        assert!(
            s.mean.data.iter().all(|p| *p == [0.0; 3]),
            "{st:?}: light from below the floor"
        );
    }

    // The medium patch beside a disk light (radius R at height h, facing
    // the floor; the patch, 37°–45° from the zenith, is outside the disk's
    // 11° cone): light sampling picks between the two by power, and the
    // irradiances add, E = E_patch + π·Le·R²/(R² + h²). (Samples enough
    // for MIS to see an error of 1% at 5 standard errors.)
    let (size, patch) = ((128, 64), (70, 74, 13, 16));
    let (r, h, le) = (0.2, 1.0, 5.0);
    let mut both = floor_under("medium.exr", rho, None);
    both["shapes"].as_array_mut().unwrap().push(json!(
        {"type": "disk", "emission": le,
         "transform": [{"scale": r}, {"rotate": {"axis": [1, 0, 0], "angle": 90}}, {"translate": [0, h, 0]}]}));
    let want = closed(size, patch, 100.0) + rho / PI * PI * le * r * r / (r * r + h * h);
    for (st, sa, spp) in [
        (Strategy::Light, SamplerKind::Independent, 1024),
        (Strategy::Mis, SamplerKind::Sobol, 1024),
        (Strategy::Bsdf, SamplerKind::Independent, 16384),
    ] {
        let (s, p) = render_in(&dir, &both, &settings(st, sa, spp, 1));
        assert_eq!(p.nan_samples, 0);
        let (m, se) = pixel_mean_se(&s, 0);
        family.add(
            format!("patch and disk {st:?} {sa:?}: {m:.6} vs {want:.6}"),
            (m - want) / se.max(1e-300),
        );
    }
    judge(&family, 32);

    // `light`, `mis` and `bsdf` agree on a whole image of a sphere on the
    // floor under the medium patch (16× the samples for bsdf, in 16×16
    // blocks, as in tests/it/agreement.rs).
    let mut scene = floor_under("medium.exr", rho, None);
    scene["camera"] = json!({"type": "perspective", "from": [0, 2.5, 5], "to": [0, 0.7, 0], "fov": 40, "resolution": [48, 32]});
    scene["shapes"].as_array_mut().unwrap().push(json!(
        {"type": "sphere", "material": "floor", "center": [0, 0.8, 0], "radius": 0.8}));
    let mut renders = Vec::new();
    for (st, spp, seed) in [
        (Strategy::Light, 256, 1),
        (Strategy::Mis, 256, 2),
        (Strategy::Bsdf, 4096, 3),
    ] {
        let set = Settings {
            seed,
            ..settings(st, SamplerKind::Independent, spp, 3)
        };
        renders.push((st, render_in(&dir, &scene, &set).0));
    }
    let mut family = Family::new();
    for (i, (a, ia)) in renders.iter().enumerate() {
        for (b, ib) in &renders[i + 1..] {
            family.compare(&format!("{a:?} vs {b:?}"), ia, ib, 16);
        }
    }
    assert!(family.len() >= 3 * 6 * 3, "{} tests", family.len());
    family.assert_all(0.01);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_keys_and_bad_files_are_errors_with_their_pointer() {
    let dir = temp_dir("envmap-bad");
    write_exr(&dir, "sky.exr", 8, 4, |_, _| [1.0; 3]);
    let good = std::fs::read(dir.join("sky.exr")).unwrap();
    std::fs::write(dir.join("cut.exr"), &good[..good.len() / 2]).unwrap();
    std::fs::write(dir.join("junk.hdr"), b"#?RADIANCE\nthis is not a header\n").unwrap();
    std::fs::write(
        dir.join("huge.hdr"),
        b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 40000 +X 80000\n",
    )
    .unwrap();
    write_exr(&dir, "nan.exr", 4, 2, |i, j| {
        if (i, j) == (3, 1) {
            [f32::NAN, 0.0, 0.0]
        } else {
            [1.0; 3]
        }
    });
    std::fs::create_dir_all(dir.join("folder.exr")).unwrap();

    let scene = |light: Value| json!({"camera": pinpoint([0.0, 0.0, 3.0], [0.0, 0.0, 0.0]), "lights": [light]});
    let cases: Vec<(Value, &str, SceneErrorKind, &str)> = vec![
        (
            json!({"type": "environment", "radiance": 1, "file": "sky.exr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "not both",
        ),
        (
            json!({"type": "environment"}),
            "/lights/0",
            SceneErrorKind::Invalid,
            "radiance (a constant sky) or file",
        ),
        (
            json!({"type": "environment", "radiance": 1, "scale": 2}),
            "/lights/0/scale",
            SceneErrorKind::Invalid,
            "applies to a map",
        ),
        (
            json!({"type": "environment", "radiance": 1, "transform": [{"rotate": {"axis": [0, 1, 0], "angle": 10}}]}),
            "/lights/0/transform",
            SceneErrorKind::Invalid,
            "applies to a map",
        ),
        (
            json!({"type": "environment", "file": "sky.exr", "scale": -1}),
            "/lights/0/scale",
            SceneErrorKind::Invalid,
            "≥ 0",
        ),
        (
            json!({"type": "environment", "file": "sky.exr", "scale": "bright"}),
            "/lights/0/scale",
            SceneErrorKind::Invalid,
            "invalid type",
        ),
        (
            json!({"type": "environment", "file": "sky.exr", "filename": "sky.exr"}),
            "/lights/0/filename",
            SceneErrorKind::Invalid,
            "unknown field `filename`",
        ),
        (
            json!({"type": "environment", "file": 7}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "invalid type",
        ),
        (
            json!({"type": "environment", "file": "sky.exr", "transform": [{"scale": 2}]}),
            "/lights/0/transform",
            SceneErrorKind::Invalid,
            "scales or shears",
        ),
        (
            json!({"type": "environment", "file": "sky.exr", "transform": [{"translate": [0, 1, 0]}]}),
            "/lights/0/transform",
            SceneErrorKind::Invalid,
            "translation",
        ),
        (
            json!({"type": "environment", "file": "sky.exr", "transform": [-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}),
            "/lights/0/transform",
            SceneErrorKind::Invalid,
            "mirrors",
        ),
        (
            json!({"type": "environment", "file": "sky.exr", "transform": [{"rotate": {"axis": [0, 0, 0], "angle": 10}}]}),
            "/lights/0/transform/0/rotate/axis",
            SceneErrorKind::Invalid,
            "axis",
        ),
        (
            json!({"type": "environment", "file": "sky.png"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "not an .exr or .hdr",
        ),
        (
            json!({"type": "environment", "file": "../sky.exr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "'..'",
        ),
        (
            json!({"type": "environment", "file": "/etc/sky.exr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "absolute",
        ),
        (
            json!({"type": "environment", "file": "missing.exr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "no such file",
        ),
        (
            json!({"type": "environment", "file": "folder.exr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "not a file",
        ),
        (
            json!({"type": "environment", "file": "cut.exr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "not a readable EXR",
        ),
        (
            json!({"type": "environment", "file": "junk.hdr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "not a readable Radiance HDR",
        ),
        (
            json!({"type": "environment", "file": "huge.hdr"}),
            "/lights/0/file",
            SceneErrorKind::TooLarge,
            "80000×40000, over the limit of 16384×8192",
        ),
        (
            json!({"type": "environment", "file": "nan.exr"}),
            "/lights/0/file",
            SceneErrorKind::Invalid,
            "texel (3, 1)",
        ),
    ];
    for (light, path, kind, needle) in cases {
        let s = scene(light.clone());
        let err = build_in(&dir, &s).map(|_| ()).unwrap_err();
        assert_eq!(
            (err.path.as_str(), err.kind),
            (path, kind),
            "{light}: {err}"
        );
        assert!(err.message.contains(needle), "{light}: {err}");
        if let (Some(f), None) = (light["file"].as_str(), light.get("radiance")) {
            if err.path.ends_with("/file") {
                assert!(err.message.contains(f), "the message names the file: {err}");
            }
        }
    }
    // Two environments, one of them a map.
    let s = json!({"camera": pinpoint([0.0, 0.0, 3.0], [0.0, 0.0, 0.0]),
                   "lights": [{"type": "environment", "file": "sky.exr"}, {"type": "environment", "radiance": 1}]});
    let err = scene::parse_value(&s).unwrap_err();
    assert_eq!(err.path, "/lights/1", "{err}");
    // Without a folder to read from (an inline scene with no asset root).
    let desc =
        scene::parse_value(&scene(json!({"type": "environment", "file": "sky.exr"}))).unwrap();
    let err = scene::build(&desc, &BuildLimits::default())
        .map(|_| ())
        .unwrap_err();
    assert_eq!(
        (err.path.as_str(), err.kind),
        ("/lights/0/file", SceneErrorKind::Unsupported),
        "{err}"
    );
    // A bundled scene reads only the bundled files.
    let err = scene::build(&desc, &BuildLimits::bundled())
        .map(|_| ())
        .unwrap_err();
    assert_eq!(err.path, "/lights/0/file", "{err}");
    assert!(
        err.message.contains("models/sky.exr"),
        "the bundled files are listed: {err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

fn map_of(scene: &render::Scene) -> std::sync::Arc<radiant::render::envmap::EnvMap> {
    let i = scene.lights.environment.expect("an environment") as usize;
    match &scene.lights.list[i] {
        Light::EnvironmentMap(m) => m.map.clone(),
        other => panic!("not a map: {other:?}"),
    }
}

#[test]
fn scenes_that_name_the_same_file_share_one_map() {
    let dir = temp_dir("envmap-share");
    write_exr(&dir, "sky.exr", 64, 32, |i, _| [i as f32, 1.0, 1.0]);
    let scene = |scale: f64| {
        json!({"camera": pinpoint([0.0, 0.0, 3.0], [0.0, 0.0, 0.0]),
               "lights": [{"type": "environment", "file": "sky.exr", "scale": scale}]})
    };
    let a = build_in(&dir, &scene(1.0)).unwrap();
    let b = build_in(&dir, &scene(2.0)).unwrap();
    assert!(
        std::sync::Arc::ptr_eq(&map_of(&a), &map_of(&b)),
        "two copies of one map"
    );
    // 12 bytes of radiance and 4 of distribution per texel.
    let m = map_of(&a);
    assert_eq!(m.distribution_bytes(), 4 * (64 * 32 + 32));
    assert_eq!(m.memory_bytes(), 12 * 64 * 32 + m.distribution_bytes());
    // A new file at the same path (an upload replaces by a rename) is a new
    // map; the scenes built before keep theirs.
    write_exr(&dir, "new.exr", 64, 32, |_, _| [3.0; 3]);
    std::fs::rename(dir.join("new.exr"), dir.join("sky.exr")).unwrap();
    let c = build_in(&dir, &scene(1.0)).unwrap();
    assert!(!std::sync::Arc::ptr_eq(&map_of(&a), &map_of(&c)));
    assert_eq!(map_of(&c).texel(5, 5), glam::Vec3::splat(3.0));
    assert_eq!(map_of(&a).texel(5, 5), glam::Vec3::new(5.0, 1.0, 1.0));
    // The bundled sky, once for every bundled scene that uses it.
    let desc = scene::parse_str(scene::bundled("showcase-sky").unwrap()).unwrap();
    let x = scene::build(&desc, &BuildLimits::bundled()).unwrap();
    let y = scene::build(&desc, &BuildLimits::bundled()).unwrap();
    assert!(std::sync::Arc::ptr_eq(&map_of(&x), &map_of(&y)));
    assert_eq!((map_of(&x).width(), map_of(&x).height()), (1024, 512));
    std::fs::remove_dir_all(&dir).unwrap();
}

async fn put(router: &axum::Router, uri: &str, body: Vec<u8>) -> StatusCode {
    let req = Request::put(uri)
        .header("content-type", "image/x-exr")
        .body(Body::from(body))
        .unwrap();
    call(router, req).await.0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_uploaded_map_lights_a_job() {
    let (state, router) = start(config("envmap-upload")).await;
    let tmp = temp_dir("envmap-upload-files");
    // Left half one colour, right half another: the camera looks along −Z
    // (u = 0, the map's left edge) … so it sees both sides of the seam.
    write_exr(&tmp, "sky.exr", 8, 4, |i, _| {
        if i < 4 {
            [1.0, 0.5, 0.25]
        } else {
            [0.25, 0.5, 1.0]
        }
    });
    let bytes = std::fs::read(tmp.join("sky.exr")).unwrap();
    assert_eq!(
        put(&router, "/v1/assets/maps/sky.exr", bytes).await,
        StatusCode::CREATED
    );
    let job = |file: &str| {
        json!({
            "scene": {
                // Straight at +X (u = ¼: the first half) with max_depth 0:
                // every pixel is the map's texel.
                "camera": {"type": "perspective", "from": [0, 0, 0], "to": [1, 0.05, 0.05], "fov": 1, "resolution": [4, 4]},
                "lights": [{"type": "environment", "file": file, "scale": 2}]
            },
            "settings": {"spp": 2, "max_depth": 0}
        })
    };
    let (s, created) = post_json(&router, &job("maps/sky.exr")).await;
    assert_eq!(s, StatusCode::CREATED, "{created}");
    let id = created["id"].as_str().unwrap().to_string();
    let done = wait_job(&router, &id, |v| {
        v["status"] != "queued" && v["status"] != "running"
    })
    .await;
    assert_eq!(done["status"], "completed", "{done}");
    let (s, exr) = get(&router, &format!("/v1/jobs/{id}/image.exr")).await;
    assert_eq!(s, StatusCode::OK);
    let img = radiant::image::decode_exr(&exr).unwrap();
    for p in &img.data {
        assert_eq!(*p, [2.0, 1.0, 0.5], "{p:?}");
    }
    // A missing map is refused when the job is submitted, at its pointer.
    let (s, v) = post_json(&router, &job("maps/missing.exr")).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(v["error"]["path"], "/scene/lights/0/file", "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("no such file"),
        "{v}"
    );

    // The dashboard's scene list (GET /v1/scenes) offers showcase-sky, its
    // light the bundled map, valid against openapi.yaml's Light schemas;
    // submitted by name it renders from the binary's files.
    let (s, scenes) = get_json(&router, "/v1/scenes").await;
    assert_eq!(s, StatusCode::OK);
    check_schema(&spec(), "SceneList", &scenes);
    let sky = scenes["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "showcase-sky")
        .unwrap_or_else(|| panic!("showcase-sky not listed: {scenes}"));
    assert_eq!(
        sky["scene"]["lights"],
        json!([{"type": "environment", "file": "models/sky.exr"}])
    );
    let (s, created) = post_json(
        &router,
        &json!({"scene": "showcase-sky", "settings": {"spp": 1, "resolution": [16, 10]}}),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{created}");
    let id = created["id"].as_str().unwrap().to_string();
    let done = wait_job(&router, &id, |v| {
        v["status"] != "queued" && v["status"] != "running"
    })
    .await;
    assert_eq!(done["status"], "completed", "{done}");
    let (_, exr) = get(&router, &format!("/v1/jobs/{id}/image.exr")).await;
    let img = radiant::image::decode_exr(&exr).unwrap();
    assert!(img
        .data
        .iter()
        .flatten()
        .all(|c| c.is_finite() && *c >= 0.0));
    assert!(img.data.iter().flatten().any(|c| *c > 0.0), "a black sky");
    state.shutdown().await;
    std::fs::remove_dir_all(&tmp).unwrap();
}
