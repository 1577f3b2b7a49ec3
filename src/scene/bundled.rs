//! The scenes shipped in `scenes/`, embedded in the binary so the server
//! needs no files to serve them.

/// (name, JSON text) of every bundled scene; the name is the file stem.
pub const BUNDLED: &[(&str, &str)] = &[
    ("cornell-box", include_str!("../../scenes/cornell-box.json")),
    ("furnace", include_str!("../../scenes/furnace.json")),
    ("materials", include_str!("../../scenes/materials.json")),
    ("small-light", include_str!("../../scenes/small-light.json")),
    ("spheres", include_str!("../../scenes/spheres.json")),
];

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
            crate::scene::build(&desc, &Default::default())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
}
