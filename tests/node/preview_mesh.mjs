#!/usr/bin/env node
// preview_mesh.mjs: loads a bvh2gltf --preview-mesh file with three.js's GLTFLoader and checks
// that it is a SkinnedMesh with one bone per joint, and that its skinned vertices, as three.js
// computes them while the animation plays, are where the BVH forward kinematics puts them.
//
// usage: node preview_mesh.mjs FILE.glb EXPECTED.json NODE_MODULES
//   EXPECTED.json: { "joints": [names in skin order], "times": [t0, t1],
//                    "vertices": [{ "index": i, "at": [[x, y, z] at t0, [x, y, z] at t1] }],
//                    "tolerance": metres }
//   NODE_MODULES: the folder holding the `three` package (../shared/tools installs it).
// Prints one line `ok bones=N vertices=M max_err=E max_move=D` and exits 0, or prints why and
// exits 1.

import fs from 'node:fs';
import path from 'node:path';
import { pathToFileURL } from 'node:url';

const [glbPath, expectedPath, modules] = process.argv.slice(2);
if (!glbPath || !expectedPath || !modules) {
  console.error('usage: node preview_mesh.mjs FILE.glb EXPECTED.json NODE_MODULES');
  process.exit(2);
}
const from = (p) => pathToFileURL(path.join(modules, p)).href;
// the same module URL GLTFLoader's own `import 'three'` resolves to, so one THREE instance
const THREE = await import(from('three/build/three.module.js'));
const { GLTFLoader } = await import(from('three/examples/jsm/loaders/GLTFLoader.js'));

const fail = (msg) => { console.log('FAIL ' + msg); process.exit(1); };
const expected = JSON.parse(fs.readFileSync(expectedPath, 'utf8'));
const bytes = fs.readFileSync(glbPath);
const buffer = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
const gltf = await new Promise((ok, err) => new GLTFLoader().parse(buffer, '', ok, err));

const skinned = [];
gltf.scene.traverse((o) => { if (o.isSkinnedMesh) skinned.push(o); });
if (skinned.length !== 1) fail(`expected one SkinnedMesh, found ${skinned.length}`);
const mesh = skinned[0];
const bones = mesh.skeleton.bones;
if (bones.length !== expected.joints.length) fail(`${bones.length} bones for ${expected.joints.length} joints`);
bones.forEach((b, k) => {
  if (!b.isBone) fail(`skeleton entry ${k} (${b.name}) is not a Bone`);
  // GLTFLoader sanitizes node names for the scene graph; compare the sanitized forms
  const want = THREE.PropertyBinding.sanitizeNodeName(expected.joints[k]);
  if (b.name !== want) fail(`bone ${k} is ${b.name}, joint ${want}`);
});
if (gltf.animations.length !== 1) fail(`expected one animation, found ${gltf.animations.length}`);

const mixer = new THREE.AnimationMixer(gltf.scene);
mixer.clipAction(gltf.animations[0]).play();
const v = new THREE.Vector3();
let maxErr = 0, maxMove = 0;
const seen = expected.times.map(() => []);
expected.times.forEach((t, k) => {
  mixer.setTime(t);
  gltf.scene.updateMatrixWorld(true);
  mesh.skeleton.update();
  for (const e of expected.vertices) {
    mesh.getVertexPosition(e.index, v); // morphs, then the bone transform (skinning)
    v.applyMatrix4(mesh.matrixWorld);
    const want = new THREE.Vector3(...e.at[k]);
    const d = v.distanceTo(want);
    if (!(d <= expected.tolerance)) fail(`vertex ${e.index} at t=${t}: three.js ${v.toArray()} vs FK ${e.at[k]} (${d})`);
    maxErr = Math.max(maxErr, d);
    seen[k].push(v.clone());
  }
});
seen[0].forEach((p, i) => { maxMove = Math.max(maxMove, p.distanceTo(seen[1][i])); });
console.log(`ok bones=${bones.length} vertices=${expected.vertices.length} max_err=${maxErr} max_move=${maxMove}`);
