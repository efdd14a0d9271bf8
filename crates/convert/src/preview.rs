//! The preview mesh (`--preview-mesh`): a small skinned stick figure bound to the skin, so a file
//! plays visibly in a viewer (a skin without a mesh shows nothing, and the validator notes it as
//! unused).
//!
//! One thin octahedron per bone, from a joint to each child joint, every vertex weighted fully to
//! the joint the bone hangs from; sized from the skeleton height. The vertices are in bind space
//! (the inverse of each inverse bind matrix gives the joint's bind transform), so the figure
//! stands in the rest pose with an identity skin and follows the joints when the animation plays.
//! [`attach`] appends the mesh to finished GLB bytes of any storage (plain or meshopt-compressed
//! views are left as they are; the mesh data is added after them, uncompressed).

use glam::{DMat4, DVec3};

use crate::animation::Model;
use crate::error::{Error, Result};
use crate::write;

/// The name of the node that carries the preview mesh.
pub const NODE_NAME: &str = "bvh2gltf_preview_mesh";

/// Share of a bone's length at which its octahedron is widest.
const WAIST: f64 = 0.2;

/// A skinned triangle mesh, in bind space.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewMesh {
    /// Vertex positions (output units, bind space).
    pub positions: Vec<[f32; 3]>,
    /// Skin joint index (an index into the skin's joint list) of every vertex; weight 1.
    pub joints: Vec<u16>,
    /// Triangle vertex indices, counter-clockwise seen from outside.
    pub indices: Vec<u32>,
}

/// Bind-space world positions of the model's skin joints (from the inverse bind matrices).
pub fn bind_positions(model: &Model) -> Vec<DVec3> {
    model
        .inverse_bind
        .iter()
        .map(|m| {
            let ibm = DMat4::from_cols_array(&m.map(f64::from));
            ibm.inverse().transform_point3(DVec3::ZERO)
        })
        .collect()
}

/// The stick figure of a model: one octahedron per parent-child pair of skin joints, weighted to
/// the parent; `height` is the skeleton height in output units (it sets the bone thickness).
/// Bones shorter than a millionth of the height are left out.
pub fn build(model: &Model, height: f64) -> PreviewMesh {
    let bind = bind_positions(model);
    let mut skin_of = vec![None; model.nodes.len()];
    for (s, &node) in model.joints.iter().enumerate() {
        if let Some(slot) = skin_of.get_mut(node) {
            *slot = Some(s);
        }
    }
    let mut mesh = PreviewMesh {
        positions: Vec::new(),
        joints: Vec::new(),
        indices: Vec::new(),
    };
    for (s, &node) in model.joints.iter().enumerate() {
        let Some(p) = model
            .nodes
            .get(node)
            .and_then(|n| n.parent)
            .and_then(|p| skin_of.get(p).copied().flatten())
        else {
            continue;
        };
        let (Some(&a), Some(&b)) = (bind.get(p), bind.get(s)) else {
            continue;
        };
        let len = (b - a).length();
        // (a NaN length is left out too)
        if len.is_nan() || len <= 1e-6 * height || p > usize::from(u16::MAX) {
            continue;
        }
        let radius = (0.1 * len)
            .clamp(0.004 * height, 0.02 * height)
            .min(0.3 * len);
        octahedron(&mut mesh, a, b, radius, p as u16);
    }
    mesh
}

/// Appends one octahedron from `a` to `b` (widest at [`WAIST`], `radius` there), weighted to `joint`.
fn octahedron(mesh: &mut PreviewMesh, a: DVec3, b: DVec3, radius: f64, joint: u16) {
    let d = (b - a).normalize();
    let reference = if d.y.abs() < 0.9 { DVec3::Y } else { DVec3::X };
    let u = d.cross(reference).normalize();
    let v = d.cross(u); // u x v = d
    let centre = a + (b - a) * WAIST;
    let base = mesh.positions.len() as u32;
    let ring = [u, v, -u, -v].map(|dir| centre + dir * radius);
    for p in [a, b].iter().chain(&ring) {
        mesh.positions.push([p.x as f32, p.y as f32, p.z as f32]);
        mesh.joints.push(joint);
    }
    for i in 0..4u32 {
        let (r0, r1) = (base + 2 + i, base + 2 + (i + 1) % 4);
        // the tail end (a) and the tip end (b), both wound counter-clockwise from outside
        mesh.indices.extend_from_slice(&[base, r1, r0]);
        mesh.indices.extend_from_slice(&[base + 1, r0, r1]);
    }
}

fn bad(e: impl std::fmt::Display) -> Error {
    Error::Encode(format!("adding the preview mesh: {e}"))
}

/// Appends bytes to the buffer and returns a buffer view over them (4-byte aligned start).
fn push_view(
    bin: &mut Vec<u8>,
    views: &mut Vec<serde_json::Value>,
    bytes: &[u8],
    target: u32,
) -> usize {
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let offset = bin.len();
    bin.extend_from_slice(bytes);
    views.push(serde_json::json!({
        "buffer": 0,
        "byteOffset": offset,
        "byteLength": bytes.len(),
        "target": target,
    }));
    views.len() - 1
}

/// GLB bytes with the mesh added: its data after the existing buffer data, a material, the mesh
/// and a node (named [`NODE_NAME`], at the scene root, no transform) with skin 0.
pub fn attach(glb: &[u8], mesh: &PreviewMesh) -> Result<Vec<u8>> {
    let file = gltf::binary::Glb::from_slice(glb).map_err(bad)?;
    let mut doc: serde_json::Value = serde_json::from_slice(&file.json).map_err(bad)?;
    let mut bin = file.bin.map(|b| b.into_owned()).unwrap_or_default();
    if mesh.positions.is_empty() {
        return Ok(glb.to_vec());
    }
    let root = doc
        .as_object_mut()
        .ok_or_else(|| bad("the JSON is not an object"))?;
    let list = |root: &mut serde_json::Map<String, serde_json::Value>,
                key: &str|
     -> Result<Vec<serde_json::Value>> {
        match root.remove(key) {
            None => Ok(Vec::new()),
            Some(serde_json::Value::Array(a)) => Ok(a),
            Some(_) => Err(bad(format!("`{key}` is not an array"))),
        }
    };
    let mut views = list(root, "bufferViews")?;
    let mut accessors = list(root, "accessors")?;
    let mut nodes = list(root, "nodes")?;
    let mut materials = list(root, "materials")?;
    let mut meshes = list(root, "meshes")?;
    if root
        .get("skins")
        .and_then(|s| s.as_array())
        .is_none_or(|s| s.is_empty())
    {
        return Err(bad("the file has no skin"));
    }
    let count = mesh.positions.len();
    let wide_joints = mesh.joints.iter().any(|&j| j > u16::from(u8::MAX));
    let wide_indices = count > usize::from(u16::MAX);

    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    let mut bytes = Vec::with_capacity(count * 12);
    for p in &mesh.positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
            bytes.extend_from_slice(&p[k].to_le_bytes());
        }
    }
    let pos_view = push_view(&mut bin, &mut views, &bytes, 34962);
    let mut bytes = Vec::new();
    for &j in &mesh.joints {
        if wide_joints {
            for c in [j, 0, 0, 0] {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
        } else {
            bytes.extend_from_slice(&[j as u8, 0, 0, 0]);
        }
    }
    let joint_view = push_view(&mut bin, &mut views, &bytes, 34962);
    let weights: Vec<u8> = mesh.joints.iter().flat_map(|_| [255u8, 0, 0, 0]).collect();
    let weight_view = push_view(&mut bin, &mut views, &weights, 34962);
    let mut bytes = Vec::new();
    for &i in &mesh.indices {
        if wide_indices {
            bytes.extend_from_slice(&i.to_le_bytes());
        } else {
            bytes.extend_from_slice(&(i as u16).to_le_bytes());
        }
    }
    let index_view = push_view(&mut bin, &mut views, &bytes, 34963);
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let first = accessors.len();
    accessors.push(serde_json::json!({
        "bufferView": pos_view, "componentType": 5126, "count": count, "type": "VEC3",
        "min": lo, "max": hi,
    }));
    accessors.push(serde_json::json!({
        "bufferView": joint_view, "componentType": if wide_joints { 5123 } else { 5121 },
        "count": count, "type": "VEC4",
    }));
    accessors.push(serde_json::json!({
        "bufferView": weight_view, "componentType": 5121, "normalized": true,
        "count": count, "type": "VEC4",
    }));
    accessors.push(serde_json::json!({
        "bufferView": index_view, "componentType": if wide_indices { 5125 } else { 5123 },
        "count": mesh.indices.len(), "type": "SCALAR",
    }));
    materials.push(serde_json::json!({
        "name": "preview",
        "pbrMetallicRoughness": {
            "baseColorFactor": [0.85, 0.55, 0.3, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.7,
        },
    }));
    meshes.push(serde_json::json!({
        "name": "preview",
        "primitives": [{
            "attributes": { "POSITION": first, "JOINTS_0": first + 1, "WEIGHTS_0": first + 2 },
            "indices": first + 3,
            "material": materials.len() - 1,
        }],
    }));
    nodes.push(serde_json::json!({ "name": NODE_NAME, "mesh": meshes.len() - 1, "skin": 0 }));
    let node = nodes.len() - 1;
    root.insert("bufferViews".into(), views.into());
    root.insert("accessors".into(), accessors.into());
    root.insert("nodes".into(), nodes.into());
    root.insert("materials".into(), materials.into());
    root.insert("meshes".into(), meshes.into());
    let scene = root.get("scene").and_then(|s| s.as_u64()).unwrap_or(0) as usize;
    let scene_nodes = root
        .get_mut("scenes")
        .and_then(|s| s.get_mut(scene))
        .and_then(|s| s.get_mut("nodes"))
        .and_then(|n| n.as_array_mut())
        .ok_or_else(|| bad("the file has no scene with nodes"))?;
    scene_nodes.push(node.into());
    let buffer = root
        .get_mut("buffers")
        .and_then(|b| b.get_mut(0))
        .and_then(|b| b.as_object_mut())
        .ok_or_else(|| bad("the file has no buffer"))?;
    buffer.insert("byteLength".into(), bin.len().into());
    let json = serde_json::to_vec(&doc).map_err(bad)?;
    let json = write::without_defaults(&json)?;
    write::glb_bytes(&write::Encoded { json, bin })
}

/// Adds the stick figure of `model` to its GLB bytes (see [`build`] and [`attach`]).
pub fn with_preview_mesh(glb: &[u8], model: &Model, height: f64) -> Result<Vec<u8>> {
    attach(glb, &build(model, height))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::animation::Node;

    fn node(name: &str, parent: Option<usize>, t: [f32; 3]) -> Node {
        Node {
            name: name.to_string(),
            parent,
            translation: t,
            rotation: [0.0, 0.0, 0.0, 1.0],
        }
    }

    /// A three-joint chain straight up, 1 unit per bone, bind = rest.
    fn chain() -> Model {
        let nodes = vec![
            node("a", None, [0.0, 0.0, 0.0]),
            node("b", Some(0), [0.0, 1.0, 0.0]),
            node("c", Some(1), [0.0, 1.0, 0.0]),
        ];
        let inverse_bind = (0..3)
            .map(|k| {
                DMat4::from_translation(DVec3::new(0.0, -(k as f64), 0.0))
                    .to_cols_array()
                    .map(|x| x as f32)
            })
            .collect();
        Model {
            nodes,
            joints: vec![0, 1, 2],
            inverse_bind,
            clip: None,
        }
    }

    #[test]
    fn one_octahedron_per_bone_weighted_to_its_parent_and_closed() {
        let m = build(&chain(), 2.0);
        assert_eq!(m.positions.len(), 12);
        assert_eq!(m.indices.len(), 48);
        assert_eq!(&m.joints[..6], &[0; 6]);
        assert_eq!(&m.joints[6..], &[1; 6]);
        // bone 0 runs from y=0 to y=1, bone 1 from y=1 to y=2
        assert_eq!(m.positions[0], [0.0, 0.0, 0.0]);
        assert_eq!(m.positions[1], [0.0, 1.0, 0.0]);
        assert_eq!(m.positions[7], [0.0, 2.0, 0.0]);
        // closed surface: every edge is used once in each direction
        let mut edges = std::collections::HashMap::new();
        for t in m.indices.chunks(3) {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(x, y), &n) in &edges {
            assert_eq!(n, 1);
            assert_eq!(edges.get(&(y, x)), Some(&1), "edge {x}-{y} has no twin");
        }
        // outward winding: each face's normal points away from the bone axis
        for t in m.indices.chunks(3) {
            let p = |i: u32| DVec3::from(m.positions[i as usize].map(f64::from));
            let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
            let n = (b - a).cross(c - a);
            let centre = (a + b + c) / 3.0;
            let axis_point = DVec3::new(0.0, centre.y, 0.0);
            assert!(n.dot(centre - axis_point) > 0.0, "face {t:?} faces inwards");
        }
    }

    #[test]
    fn thickness_follows_the_height_within_limits() {
        let wide = build(&chain(), 100.0);
        let thin = build(&chain(), 1.0);
        let r = |m: &PreviewMesh| {
            DVec3::from(m.positions[2].map(f64::from))
                .x
                .abs()
                .max(DVec3::from(m.positions[2].map(f64::from)).z.abs())
        };
        // 0.1 x length = 0.1, clamped to [0.004 h, 0.02 h] and to 0.3 x length
        assert!((r(&thin) - 0.02).abs() < 1e-6, "{}", r(&thin));
        assert!((r(&wide) - 0.3).abs() < 1e-6, "{}", r(&wide));
    }
}
