// How a game plays a bvh2gltf clip (converted with --ik-targets) in three.js with the IK pass.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { createIK } from './bvh2gltf-ik.mjs';

// `glb`: the file's bytes (ArrayBuffer); in a browser `await new GLTFLoader().loadAsync(url)`.
// (Files written with --compress meshopt need `loader.setMeshoptDecoder(MeshoptDecoder)` first.)
export async function loadCharacter(glb) {
  const gltf = await new GLTFLoader().parseAsync(glb, '');
  const clip = gltf.animations[0];
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(clip).play();
  const ik = createIK(gltf, clip); // the chains of the clip's extras.bvh2gltf.ik
  return {
    gltf, mixer, action, ik,
    // Each frame: sample the clip, then put the effectors onto their IK targets.
    update(dt) {
      mixer.update(dt);
      ik.applyIK();
    },
  };
}

// In the game loop:
//   const character = await loadCharacter(bytes);
//   scene.add(character.gltf.scene);
//   renderer.setAnimationLoop(() => {
//     character.update(clock.getDelta());
//     renderer.render(scene, camera);
//   });
