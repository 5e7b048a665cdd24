// The meshopt decoder for examples/threejs only (its WebAssembly compiles on load, which the
// report pages' Content Security Policy forbids): window.MeshoptDecoder.
export { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';
