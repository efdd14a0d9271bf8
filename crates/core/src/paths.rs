//! Path rules shared by the runtime (buffer URIs) and the pipeline (output names).

use std::path::Path;

/// True for `a/b.bin`-style paths: every `/`-separated part a plain name (no `.`, `..`, root,
/// drive or backslash).
pub fn is_plain_relative(p: &str) -> bool {
    !p.is_empty()
        && p.split('/').all(|part| {
            let mut c = Path::new(part).components();
            matches!(
                (c.next(), c.next()),
                (Some(std::path::Component::Normal(_)), None)
            ) && !part.contains('\\')
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffer_uris_must_stay_beside_the_file() {
        for ok in ["a.bin", "sub/a.bin", "a b.bin"] {
            assert!(is_plain_relative(ok), "{ok}");
        }
        for bad in [
            "",
            "/etc/passwd",
            "../a.bin",
            "sub/../../a.bin",
            "./a.bin",
            "a\\..\\b",
            "sub//a.bin",
        ] {
            assert!(!is_plain_relative(bad), "{bad}");
        }
    }
}
