//! The scenes shipped in `scenes/`, embedded in the binary so the server
//! needs no files to serve them.

/// (name, JSON text) of every bundled scene; the name is the file stem.
pub const BUNDLED: &[(&str, &str)] = &[
    ("cornell-box", include_str!("../../scenes/cornell-box.json")),
    (
        "cornell-sphere",
        include_str!("../../scenes/cornell-sphere.json"),
    ),
    ("furnace", include_str!("../../scenes/furnace.json")),
    ("materials", include_str!("../../scenes/materials.json")),
    ("showcase", include_str!("../../scenes/showcase.json")),
    (
        "showcase-sky",
        include_str!("../../scenes/showcase-sky.json"),
    ),
    ("small-light", include_str!("../../scenes/small-light.json")),
    ("spheres", include_str!("../../scenes/spheres.json")),
];

/// (path, bytes) of the files the bundled scenes use, by their path
/// relative to `scenes/`.
pub const BUNDLED_ASSETS: &[(&str, &[u8])] = &[
    (
        "models/still-life.glb",
        include_bytes!("../../scenes/models/still-life.glb"),
    ),
    (
        "models/showcase.glb",
        include_bytes!("../../scenes/models/showcase.glb"),
    ),
    (
        "models/sky.exr",
        include_bytes!("../../scenes/models/sky.exr"),
    ),
];

/// A bundled file by its path relative to `scenes/`.
pub fn bundled_asset(path: &str) -> Option<&'static [u8]> {
    BUNDLED_ASSETS
        .iter()
        .find(|(p, _)| *p == path)
        .map(|(_, b)| *b)
}

/// A reference image shipped with a bundled scene, for measuring the true
/// error of renders of it (`radiant compare --reference`, a job's
/// `reference`). It holds only for the settings it names.
pub struct BundledReference {
    /// The scene's name.
    pub name: &'static str,
    /// Linear float EXR.
    pub exr: &'static [u8],
    /// `[width, height]`.
    pub resolution: [u32; 2],
    /// The `max_depth` it was rendered with (in radiant's counting).
    pub max_depth: u32,
    /// How it was made.
    pub about: &'static str,
}

/// Every bundled reference (`scenes/references/`).
pub const REFERENCES: &[BundledReference] = &[
    BundledReference {
        name: "cornell-box",
        exr: include_bytes!("../../scenes/references/cornell-box.exr"),
        resolution: [256, 256],
        max_depth: 7,
        about: "Mitsuba 3.9.1 path tracer (llvm_ad_rgb), 16 896 spp, box filter; \
                7 bounces (max_depth 7) with roulette from bounce 4",
    },
    BundledReference {
        name: "cornell-sphere",
        exr: include_bytes!("../../scenes/references/cornell-sphere.exr"),
        resolution: [256, 256],
        max_depth: 7,
        about: "Mitsuba 3.9.1 path tracer (llvm_ad_rgb), 16 384 spp, box filter; \
                7 bounces (max_depth 7) with roulette from bounce 4 \
                (benches/anchors/mitsuba_reference.py)",
    },
];

/// The bundled reference of a scene.
pub fn bundled_reference(name: &str) -> Option<&'static BundledReference> {
    REFERENCES.iter().find(|r| r.name == name)
}

/// The JSON text of a bundled scene.
pub fn bundled(name: &str) -> Option<&'static str> {
    BUNDLED.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_bundled_scene_parses_and_builds() {
        for (name, text) in super::BUNDLED {
            let desc = crate::scene::parse_str(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            crate::scene::build(&desc, &crate::scene::BuildLimits::bundled())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn every_bundled_reference_decodes_at_its_stated_size() {
        for r in super::REFERENCES {
            assert!(
                super::bundled(r.name).is_some(),
                "{}: no such scene",
                r.name
            );
            let img = crate::image::decode_exr(r.exr).unwrap();
            assert_eq!([img.width, img.height], r.resolution, "{}", r.name);
        }
    }
}
