//! [`Bvh`] -> BVH text: the hierarchy (tab-indented), then the motion table, one frame per line.
//!
//! Numbers are written in Rust's shortest round-trip form, so [`crate::parse()`] reads back the
//! same `f64` values. End Sites are written as `End Site` blocks (the parser names them
//! `<parent>_end` again). Joints must be stored depth-first, as the parser stores them.

use std::fmt::Write;

use crate::model::Bvh;

/// The BVH text of a model (see the module docs). Non-finite numbers are written as `nan`/`inf`,
/// which the parser refuses: a model read from a file never holds them.
pub fn to_text(bvh: &Bvh) -> String {
    let mut out = String::from("HIERARCHY\n");
    let children = bvh.child_lists();
    let num = |v: f64| -> String {
        if v == 0.0 {
            "0".to_string()
        } else {
            format!("{v}")
        }
    };
    // depth-first, with an explicit stack: (joint, depth, closing)
    let mut stack: Vec<(usize, usize, bool)> = bvh.roots().map(|r| (r, 0, false)).collect();
    stack.reverse();
    while let Some((j, depth, closing)) = stack.pop() {
        let pad = "\t".repeat(depth);
        if closing {
            let _ = writeln!(out, "{pad}}}");
            continue;
        }
        let joint = &bvh.joints[j];
        let keyword = if joint.end_site {
            "End Site".to_string()
        } else if joint.parent.is_none() {
            format!("ROOT {}", joint.name)
        } else {
            format!("JOINT {}", joint.name)
        };
        let o = joint.offset;
        let _ = writeln!(out, "{pad}{keyword}\n{pad}{{");
        let _ = writeln!(
            out,
            "{pad}\tOFFSET {} {} {}",
            num(o[0]),
            num(o[1]),
            num(o[2])
        );
        if !joint.end_site {
            let names: Vec<&str> = joint.channels.iter().map(|c| c.name()).collect();
            let _ = writeln!(
                out,
                "{pad}\tCHANNELS {}{}{}",
                names.len(),
                if names.is_empty() { "" } else { " " },
                names.join(" ")
            );
        }
        stack.push((j, depth, true));
        for &c in children[j].iter().rev() {
            stack.push((c, depth + 1, false));
        }
    }
    let _ = writeln!(
        out,
        "MOTION\nFrames: {}\nFrame Time: {}",
        bvh.frames,
        num(bvh.frame_time)
    );
    for i in 0..bvh.frames.min(bvh.motion.len() / bvh.channels.max(1)) {
        let line: Vec<String> = bvh.frame(i).iter().map(|&v| num(v)).collect();
        out.push_str(&line.join(" "));
        out.push('\n');
    }
    out
}
