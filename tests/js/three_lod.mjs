// Draw a GLB's MSFT_lod levels as three.js does with three-gltf-extensions' MSFT_lod loader:
// load it, play each animation at each of its keyframe times (and the rest pose first), and
// print per pose every THREE.LOD level's meshes: glTF mesh index, world matrix (column-major)
// and morph target influences. Images are dropped (Node has no image decoder).
// Usage: node three_lod.mjs FILE.glb
import { readFileSync } from "node:fs";
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import GLTFLodExtension from "three-gltf-extensions/loaders/MSFT_lod/MSFT_lod.js";

globalThis.ProgressEvent ??= class extends Event {  // what three's FileLoader reports with
  constructor(type, init = {}) { super(type); Object.assign(this, init); }
};
const data = readFileSync(process.argv[2]);
const jsonLength = data.readUInt32LE(12);
const json = JSON.parse(data.subarray(20, 20 + jsonLength).toString());
const bin = data.subarray(28 + jsonLength, 28 + jsonLength + data.readUInt32LE(20 + jsonLength));
for (const key of ["images", "textures", "samplers"]) delete json[key];
for (const material of json.materials || []) {
  for (const key of ["pbrMetallicRoughness", "normalTexture", "emissiveTexture", "occlusionTexture"]) delete material[key];
}
json.buffers[0].uri = "data:application/octet-stream;base64," + Buffer.from(bin).toString("base64");

const loader = new GLTFLoader();
loader.register((parser) => new GLTFLodExtension(parser));
loader.parse(JSON.stringify(json), "", (gltf) => {
  const lods = [];
  gltf.scene.traverse((object) => { if (object.isLOD) lods.push(object); });
  const poses = [];
  const sample = (animation, time) => {
    gltf.scene.updateMatrixWorld(true);
    poses.push({ animation, time, lods: lods.map((lod) => lod.levels.map((level) => {
      const meshes = [];
      level.object.traverse((object) => { if (object.isMesh) meshes.push(object); });
      return meshes.map((mesh) => ({
        mesh: gltf.parser.associations.get(mesh)?.meshes,
        world: Array.from(mesh.matrixWorld.elements),
        influences: Array.from(mesh.morphTargetInfluences || []),
      }));
    })) });
  };
  sample(null, null);
  const mixer = new THREE.AnimationMixer(gltf.scene);
  for (const clip of gltf.animations) {
    const action = mixer.clipAction(clip);
    action.play();
    const times = [...new Set(clip.tracks.flatMap((track) => Array.from(track.times)))].sort((a, b) => a - b);
    for (const time of times) {
      mixer.setTime(time);
      sample(clip.name, time);
    }
    action.stop();
  }
  console.log(JSON.stringify({ lods: lods.length, poses }));
}, (error) => { console.error(String(error)); process.exit(1); });
