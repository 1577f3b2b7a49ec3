//! Files a scene refers to (glTF models, their buffers and images,
//! environment maps), found only inside one folder: the scene file's folder for the CLI, the asset
//! folder for the server.
//!
//! A reference is a relative path with `/` between its parts. Absolute
//! paths, `..`, backslashes, empty parts, `file:` and every other URI
//! scheme are refused before any file is touched; after the join, the
//! canonical path must still be inside the canonical folder, so a symbolic
//! link cannot lead out either.

use crate::render::envmap::{EnvMap, Format};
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

/// What identifies the contents of a file a reference names, without
/// reading it: the bundled file's name, or the canonical path with its size,
/// modification time and (on Unix) inode. An upload replaces a file by a
/// rename, so a new upload is a new key.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum FileKey {
    Bundled(String),
    Disk {
        path: PathBuf,
        len: u64,
        modified: Option<std::time::SystemTime>,
        inode: u64,
    },
}

impl AssetRoot {
    /// The key of the file `rel` names (checked as [`AssetRoot::resolve`]
    /// checks it).
    pub fn key(&self, rel: &str) -> Result<FileKey, AssetError> {
        if self.root.is_none() {
            return Ok(FileKey::Bundled(check_relative(rel)?.join("/")));
        }
        let path = self.resolve(rel)?;
        let meta = std::fs::metadata(&path)
            .map_err(|e| AssetError(format!("{rel:?} cannot be read: {}", io_reason(&e))))?;
        #[cfg(unix)]
        let inode = std::os::unix::fs::MetadataExt::ino(&meta);
        #[cfg(not(unix))]
        let inode = 0;
        Ok(FileKey::Disk {
            path,
            len: meta.len(),
            modified: meta.modified().ok(),
            inode,
        })
    }
}

/// The largest environment map file read, in bytes.
pub const MAX_MAP_BYTES: u64 = 1 << 30;

/// Environment maps by file: every scene that names the same file (the
/// same contents, by [`FileKey`]) shares one decoded map and its
/// distribution. Entries are weak, so a map lives as long as a scene
/// holds it, and the few most recently used are also held strongly, so the
/// check of a job at submission and its build, or one job after another,
/// decode it once.
struct MapCache {
    maps: std::collections::HashMap<FileKey, std::sync::Weak<EnvMap>>,
    recent: std::collections::VecDeque<std::sync::Arc<EnvMap>>,
}

/// How many maps [`MapCache`] keeps alive without a scene holding them.
const RECENT_MAPS: usize = 2;

fn map_cache() -> &'static std::sync::Mutex<MapCache> {
    static CACHE: std::sync::OnceLock<std::sync::Mutex<MapCache>> = std::sync::OnceLock::new();
    CACHE.get_or_init(|| {
        std::sync::Mutex::new(MapCache {
            maps: Default::default(),
            recent: Default::default(),
        })
    })
}

/// Why an environment map could not be had: the message, and whether it
/// was over a size limit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MapLoadError {
    pub message: String,
    pub too_large: bool,
}

/// The environment map file `rel` names under `root`, decoded (or shared
/// from the cache).
pub fn environment_map(
    root: &AssetRoot,
    rel: &str,
) -> Result<std::sync::Arc<EnvMap>, MapLoadError> {
    let fail = |e: AssetError| MapLoadError {
        message: e.0,
        too_large: false,
    };
    let Some(format) = Format::of_name(rel) else {
        return Err(MapLoadError {
            message: format!("{rel:?} is not an .exr or .hdr file"),
            too_large: false,
        });
    };
    let key = root.key(rel).map_err(fail)?;
    if let FileKey::Disk { len, .. } = &key {
        if *len > MAX_MAP_BYTES {
            return Err(MapLoadError {
                message: format!("{rel:?} is {len} bytes, over the limit of {MAX_MAP_BYTES}"),
                too_large: true,
            });
        }
    }
    let lock = || map_cache().lock().unwrap_or_else(|e| e.into_inner());
    {
        let mut cache = lock();
        if let Some(map) = cache.maps.get(&key).and_then(std::sync::Weak::upgrade) {
            remember(&mut cache, &map);
            return Ok(map);
        }
    }
    // Decoded outside the lock: another file's jobs need not wait.
    let bytes = root.read(rel, MAX_MAP_BYTES).map_err(fail)?;
    let map = EnvMap::decode(&bytes, format).map_err(|e| MapLoadError {
        message: format!("{rel:?}: {}", e.message),
        too_large: e.too_large,
    })?;
    let map = std::sync::Arc::new(map);
    let mut cache = lock();
    // Whoever decoded it first wins, so that both share one.
    let map = match cache.maps.get(&key).and_then(std::sync::Weak::upgrade) {
        Some(first) => first,
        None => {
            cache.maps.retain(|_, w| w.strong_count() > 0);
            cache.maps.insert(key, std::sync::Arc::downgrade(&map));
            map
        }
    };
    remember(&mut cache, &map);
    Ok(map)
}

fn remember(cache: &mut MapCache, map: &std::sync::Arc<EnvMap>) {
    cache.recent.retain(|m| !std::sync::Arc::ptr_eq(m, map));
    cache.recent.push_front(map.clone());
    cache.recent.truncate(RECENT_MAPS);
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
