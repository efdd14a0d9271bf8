//! The integration tests, in one test binary (one build of the helpers, one link).
//!
//! Tests that need the third-party corpora or tools beside the repository (`../shared/corpus`,
//! `../shared/corpus-edge`, `../shared/tools`) are `#[ignore = "needs ../shared"]`: `cargo test`
//! passes on a fresh clone and lists them as ignored; `cargo test -- --include-ignored` runs them,
//! and there a missing `../shared` is a failure.

mod util;

mod bounded;
mod build_script;
mod bundles;
mod cli;
mod clips;
mod corpus;
mod docs;
mod edge;
mod external_tools;
mod features;
mod gltf_input;
mod malformed;
mod pipeline;
mod preview;
mod props;
mod readme_blocks;
mod report;
#[cfg(unix)]
mod watch;
