//! Files a scene refers to (glTF models, their buffers and images), found
//! only inside one folder: the scene file's folder for the CLI, the asset
//! folder for the server.
//!
//! A reference is a relative path with `/` between its parts. Absolute
//! paths, `..`, backslashes, empty parts, `file:` and every other URI
//! scheme are refused before any file is touched; after the join, the
//! canonical path must still be inside the canonical folder, so a symbolic
//! link cannot lead out either.

use std::path::{Path, PathBuf};

/// Why a reference was refused or could not be read; the message names the
/// reference as it was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AssetError(pub String);

impl std::fmt::Display for AssetError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Checks the form of a relative reference without touching the disk, and
/// returns its parts.
pub fn check_relative(rel: &str) -> Result<Vec<&str>, AssetError> {
    let refuse = |why: &str| Err(AssetError(format!("{rel:?} is refused: {why}")));
    if rel.is_empty() {
        return refuse("the path is empty");
    }
    if rel.starts_with('/') || rel.starts_with('\\') {
        return refuse("absolute paths are not allowed; give a path relative to the asset folder");
    }
    if let Some(colon) = rel.find(':') {
        let scheme = &rel[..colon];
        if scheme.eq_ignore_ascii_case("file") {
            return refuse("file: URIs are not allowed; give a path relative to the asset folder");
        }
        if !scheme.is_empty()
            && scheme
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
        {
            return refuse(&format!(
                "{scheme}: URIs are not allowed; give a path relative to the asset folder"
            ));
        }
        return refuse("':' is not allowed in a path");
    }
    if rel.contains('\\') {
        return refuse("use '/' between the parts of a path, not '\\'");
    }
    if rel.contains('\0') {
        return refuse("the path contains a NUL byte");
    }
    let parts: Vec<&str> = rel.split('/').collect();
    for p in &parts {
        match *p {
            ".." => return refuse("'..' would leave the asset folder"),
            "" => return refuse("the path has an empty part ('//' or a trailing '/')"),
            _ => {}
        }
    }
    Ok(parts.into_iter().filter(|p| *p != ".").collect())
}

/// Decodes `%XX` escapes (glTF URIs are URI-encoded), refusing bad ones.
pub fn percent_decode(uri: &str) -> Result<String, AssetError> {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = bytes
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok());
            let Some(b) = hex else {
                return Err(AssetError(format!("{uri:?} has a bad %-escape")));
            };
            out.push(b);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| AssetError(format!("{uri:?} is not UTF-8 once decoded")))
}

/// Where references are resolved: a folder, or the files bundled in the
/// binary with the bundled scenes (`scenes/models/`, see
/// [`super::bundled_asset`]), so a bundled scene needs no files on disk.
#[derive(Clone, Debug)]
pub struct AssetRoot {
    /// None: the bundled files.
    root: Option<PathBuf>,
}

impl AssetRoot {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        AssetRoot {
            root: Some(root.into()),
        }
    }

    /// The files bundled with the bundled scenes.
    pub fn bundled() -> Self {
        AssetRoot { root: None }
    }

    /// The folder, unless these are the bundled files.
    pub fn path(&self) -> Option<&Path> {
        self.root.as_deref()
    }

    /// The file `rel` names, checked to lie inside the folder. `rel` is
    /// relative to the folder; `what` says what refers to it, for errors.
    pub fn resolve(&self, rel: &str) -> Result<PathBuf, AssetError> {
        let parts = check_relative(rel)?;
        let Some(root) = &self.root else {
            return Err(AssetError(format!(
                "{rel:?} is a bundled file, not one on disk"
            )));
        };
        let mut p = root.clone();
        p.extend(parts);
        let canon_root = root.canonicalize().map_err(|e| {
            AssetError(format!(
                "the asset folder {} cannot be opened: {e}",
                root.display()
            ))
        })?;
        let canon = p
            .canonicalize()
            .map_err(|e| AssetError(format!("{rel:?} cannot be opened: {}", io_reason(&e))))?;
        if !canon.starts_with(&canon_root) {
            return Err(AssetError(format!(
                "{rel:?} is refused: it leads outside the asset folder (through a link)"
            )));
        }
        if !canon.is_file() {
            return Err(AssetError(format!("{rel:?} is not a file")));
        }
        Ok(canon)
    }

    /// Reads the file `rel` names, at most `max_bytes` of it.
    pub fn read(&self, rel: &str, max_bytes: u64) -> Result<Vec<u8>, AssetError> {
        if self.root.is_none() {
            let key = check_relative(rel)?.join("/");
            return super::bundled_asset(&key)
                .map(<[u8]>::to_vec)
                .ok_or_else(|| {
                    AssetError(format!(
                        "{rel:?}: a bundled scene can only use the bundled files ({})",
                        super::BUNDLED_ASSETS
                            .iter()
                            .map(|(n, _)| *n)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ))
                });
        }
        let p = self.resolve(rel)?;
        let len = std::fs::metadata(&p)
            .map_err(|e| AssetError(format!("{rel:?} cannot be read: {}", io_reason(&e))))?
            .len();
        if len > max_bytes {
            return Err(AssetError(format!(
                "{rel:?} is {len} bytes, over the limit of {max_bytes}"
            )));
        }
        std::fs::read(&p)
            .map_err(|e| AssetError(format!("{rel:?} cannot be read: {}", io_reason(&e))))
    }
}

fn io_reason(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "no such file".into(),
        std::io::ErrorKind::PermissionDenied => "permission denied".into(),
        _ => e.to_string(),
    }
}

/// `rel` joined to the folder of `base` (both relative references), as a
/// reference from the asset folder: how a URI inside a .gltf is resolved.
pub fn join_beside(base: &str, rel: &str) -> String {
    match base.rfind('/') {
        Some(i) => format!("{}/{}", &base[..i], rel),
        None => rel.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_are_refused_before_the_disk_is_touched() {
        for (rel, needle) in [
            ("../secret.glb", "'..'"),
            ("models/../../x.glb", "'..'"),
            ("/etc/passwd", "absolute"),
            ("\\windows\\x.glb", "absolute"),
            ("file:///etc/passwd", "file: URIs"),
            ("FILE:x.glb", "file: URIs"),
            ("http://example.com/x.glb", "http: URIs"),
            ("c:x.glb", "c: URIs"),
            ("models\\x.glb", "'/'"),
            ("models//x.glb", "empty part"),
            ("", "empty"),
        ] {
            let e = check_relative(rel).unwrap_err();
            assert!(
                e.0.contains(needle) && e.0.contains(&format!("{rel:?}")),
                "{rel}: {e}"
            );
        }
        assert_eq!(
            check_relative("models/./duck.glb").unwrap(),
            vec!["models", "duck.glb"]
        );
    }

    #[test]
    fn percent_escapes_decode_before_the_check() {
        let d = percent_decode("%2E%2e/escape.bin").unwrap();
        assert_eq!(d, "../escape.bin");
        assert!(check_relative(&d).is_err());
        assert_eq!(percent_decode("a%20b.png").unwrap(), "a b.png");
        assert!(percent_decode("a%2").is_err());
    }

    #[test]
    fn links_out_of_the_folder_are_refused() {
        let dir = std::env::temp_dir().join(format!("radiant-assets-{}", std::process::id()));
        let inside = dir.join("root");
        std::fs::create_dir_all(&inside).unwrap();
        std::fs::write(dir.join("outside.bin"), b"x").unwrap();
        std::fs::write(inside.join("ok.bin"), b"y").unwrap();
        let root = AssetRoot::new(&inside);
        assert_eq!(root.read("ok.bin", 10).unwrap(), b"y");
        assert!(root
            .read("ok.bin", 0)
            .unwrap_err()
            .0
            .contains("over the limit"));
        assert!(root
            .resolve("missing.bin")
            .unwrap_err()
            .0
            .contains("no such file"));
        #[cfg(unix)]
        {
            let _ = std::fs::remove_file(inside.join("link.bin"));
            std::os::unix::fs::symlink(dir.join("outside.bin"), inside.join("link.bin")).unwrap();
            assert!(root.resolve("link.bin").unwrap_err().0.contains("outside"));
        }
        assert_eq!(
            join_beside("models/duck.gltf", "duck.bin"),
            "models/duck.bin"
        );
        assert_eq!(join_beside("duck.gltf", "duck.bin"), "duck.bin");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
