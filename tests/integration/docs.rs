//! The README's code that other files hold too.

use std::path::Path;

/// The README's three.js block is `runtime/three/example.mjs`, the file the agreement test runs.
#[test]
fn readme_three_js_block_is_the_example_the_test_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let example = std::fs::read_to_string(root.join("runtime/three/example.mjs")).unwrap();
    let section = readme
        .split("## The IK pass in three.js")
        .nth(1)
        .expect("README has a section \"The IK pass in three.js\"");
    let block = section
        .split("```js\n")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .expect("the section has a ```js block");
    assert_eq!(
        block, example,
        "README's three.js block differs from runtime/three/example.mjs"
    );
}
