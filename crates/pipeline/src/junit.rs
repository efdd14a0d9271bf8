//! JUnit XML of a `check` run, in the shape common CI reporters read (GitLab, Jenkins, GitHub
//! test-report actions): `<testsuites>` holding one `<testsuite>` with one `<testcase>` per asset;
//! a failed asset has a `<failure message=... type="check">` with every reason, and every case
//! carries its figures in `<system-out>`.
//!
//! `classname` is the input's folder with `/` turned into `.`, `name` its file name, so reporters
//! group assets by folder.

use std::fmt::Write as _;

use super::check::CheckReport;
use super::svg::esc as escape;

/// `classname` and `name` of an asset's test case.
fn case_names(input: &str) -> (String, String) {
    match input.rsplit_once('/') {
        Some((dir, file)) => (dir.replace('/', "."), file.to_string()),
        None => ("bvh2gltf".to_string(), input.to_string()),
    }
}

/// The JUnit XML document of a check report.
pub fn junit(r: &CheckReport) -> String {
    let mut x = String::new();
    let suite = escape(&format!("bvh2gltf check ({})", r.config));
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<testsuites name="{suite}" tests="{}" failures="{}" errors="0" time="{:.3}">"#,
        r.assets.len(),
        r.failed,
        r.seconds
    );
    let _ = writeln!(
        x,
        r#"  <testsuite name="{suite}" tests="{}" failures="{}" errors="0" skipped="0" time="{:.3}">"#,
        r.assets.len(),
        r.failed,
        r.seconds
    );
    for a in &r.assets {
        let (class, name) = case_names(&a.input);
        let _ = writeln!(
            x,
            r#"    <testcase classname="{}" name="{}" file="{}" time="{:.3}">"#,
            escape(&class),
            escape(&name),
            escape(&a.input),
            a.seconds
        );
        if !a.pass {
            let first = a.reasons.first().map_or("failed", String::as_str);
            let _ = writeln!(
                x,
                r#"      <failure message="{}" type="check">{}</failure>"#,
                escape(first),
                escape(&a.reasons.join("\n"))
            );
        }
        let _ = writeln!(x, "      <system-out>{}</system-out>", escape(&a.figures()));
        let _ = writeln!(x, "    </testcase>");
    }
    let _ = writeln!(x, "  </testsuite>");
    let _ = writeln!(x, "</testsuites>");
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_covers_markup_and_control_characters() {
        assert_eq!(
            escape("a<b>&\"c\"'d'\u{1}\n"),
            "a&lt;b&gt;&amp;&quot;c&quot;&apos;d&apos;\u{FFFD}\n"
        );
    }

    #[test]
    fn case_names_group_by_folder() {
        assert_eq!(
            case_names("samples/sub/walk.bvh"),
            ("samples.sub".to_string(), "walk.bvh".to_string())
        );
        assert_eq!(
            case_names("walk.bvh"),
            ("bvh2gltf".to_string(), "walk.bvh".to_string())
        );
    }
}
