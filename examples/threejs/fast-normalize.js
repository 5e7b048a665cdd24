// Shade a meshprep-tagged glTF with three.js, normalizing the interpolated normal either
// exactly or with the tag's polynomial P(d) ≈ 1/sqrt(d), d = N·N.
(function () {
  'use strict';
  const GAIN = 16;
  const canvas = document.getElementById('view');
  const differenceCanvas = document.getElementById('difference');
  const status = document.getElementById('status');
  document.getElementById('gain').textContent = String(GAIN);

  // No antialiasing: each pixel is one shaded fragment, so exact and fast differ only there.
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: false, preserveDrawingBuffer: true });
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x000000);
  const camera = new THREE.PerspectiveCamera(35, canvas.width / canvas.height, 0.01, 100);
  // One light from the eye and no ambient light; with a rough dielectric (roughness 1, the
  // GGX lobe flat) every pixel's light is the diffuse term, which scales exactly with the
  // length of N, plus a specular term that all but ignores it: the intensity error is at
  // most the relative length error of the normal (tests/test_threejs_example.py).
  const light = new THREE.DirectionalLight(0xffffff, 2.6);
  camera.add(light);
  camera.add(light.target);
  light.position.set(0, 0, 0);
  light.target.position.set(0, 0, -1);
  scene.add(camera);

  const state = { root: null, meshes: [], tags: null, mode: 'exact', mixer: null, check: null };
  const clock = new THREE.Clock();

  function tagOf(object) {
    for (let o = object; o; o = o.parent) if (o.userData && o.userData.meshprep) return o.userData.meshprep;
    return null;
  }

  function recommended(tags) {
    const entry = tags.approximations.find((a) => a.degree === tags.recommended_degree);
    if (!entry) throw new Error('the tag recommends no degree (no polynomial met its error budget)');
    return entry;
  }

  // GLSL float literal that reads back to the same float32 (the tags hold float32 values).
  const literal = (x) => { const s = x.toPrecision(9); return /[.e]/.test(s) ? s : s + '.0'; };

  function fastNormalizeGLSL(coefficients) {
    let horner = literal(coefficients[coefficients.length - 1]);
    for (let i = coefficients.length - 2; i >= 0; i--) horner = `${literal(coefficients[i])} + d * (${horner})`;
    return `vec3 fastNormalize(vec3 n) {\n  float d = dot(n, n);\n  return n * (${horner});\n}\n`;
  }

  const EXACT_LINE = 'vec3 normal = normalize( vNormal );';

  function fastMaterial(base, entry) {
    const material = base.clone();
    const glsl = fastNormalizeGLSL(entry.coefficients);
    material.onBeforeCompile = (shader) => {
      const chunk = THREE.ShaderChunk.normal_fragment_begin;
      if (!chunk.includes(EXACT_LINE)) throw new Error('three.js changed normal_fragment_begin');
      shader.fragmentShader = shader.fragmentShader
        .replace('#include <normal_fragment_begin>', chunk.replace(EXACT_LINE, 'vec3 normal = fastNormalize( vNormal );'))
        .replace('void main() {', glsl + 'void main() {');
    };
    material.customProgramCacheKey = () => 'meshprep-fast:' + entry.coefficients.join(',');
    return material;
  }

  // The tag's Θ against the file's normals as this page holds them: three.js's decoding
  // (normalized integers as max(c / (2^(b-1) - 1), -1)), rounded to float32 and normalized
  // in float32, as a vertex shader does. Mesh space only; `meshprep check` also measures
  // every pose the tag names.
  function checkTag(object, tags) {
    const normal = object.geometry.getAttribute('normal');
    if (!normal) return { low: 1, below: 0 };
    const f = Math.fround;
    const unit = new Float64Array(normal.count * 3);
    for (let i = 0; i < normal.count; i++) {
      const x = f(normal.getX(i)), y = f(normal.getY(i)), z = f(normal.getZ(i));
      const r = f(Math.sqrt(f(f(f(x * x) + f(y * y)) + f(z * z))));
      unit[3 * i] = f(x / r); unit[3 * i + 1] = f(y / r); unit[3 * i + 2] = f(z / r);
    }
    const index = object.geometry.index;
    const corners = index ? index.count : normal.count;
    const at = (k) => (index ? index.getX(k) : k);
    const dot = (a, b) => unit[3 * a] * unit[3 * b] + unit[3 * a + 1] * unit[3 * b + 1] + unit[3 * a + 2] * unit[3 * b + 2];
    let low = 1, below = 0;
    for (let k = 0; k + 2 < corners; k += 3) {
      const a = at(k), b = at(k + 1), c = at(k + 2);
      const cos = Math.min(dot(a, b), dot(b, c), dot(c, a));
      low = Math.min(low, cos);
      if (cos < tags.theta) below++;
    }
    return { low, below };
  }

  function show(gltf) {
    if (state.root) scene.remove(state.root);
    state.root = gltf.scene;
    state.meshes = [];
    state.tags = null;
    gltf.scene.traverse((object) => {
      if (!object.isMesh) return;
      const tags = tagOf(object);
      if (!tags) return;
      const exact = new THREE.MeshStandardMaterial({ color: 0xffffff, roughness: 1, metalness: 0 });
      const entry = recommended(tags);
      state.meshes.push({ object, exact, fast: fastMaterial(exact, entry) });
      state.tags = state.tags || tags;
      const one = checkTag(object, tags);
      state.check = state.check || { low: 1, below: 0, theta: tags.theta };
      state.check.low = Math.min(state.check.low, one.low);
      state.check.below += one.below;
    });
    state.mixer = gltf.animations.length ? new THREE.AnimationMixer(gltf.scene) : null;
    for (const clip of gltf.animations) state.mixer.clipAction(clip).play();
    state.animations = gltf.animations.map((clip) => clip.name);
    if (!state.meshes.length) throw new Error('no mesh in this file has extras.meshprep: refine it with meshprep first');
    scene.add(gltf.scene);
    const sphere = new THREE.Box3().setFromObject(gltf.scene).getBoundingSphere(new THREE.Sphere());
    const distance = sphere.radius / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2));
    camera.position.copy(sphere.center).add(new THREE.Vector3(0.5, 0.25, -1).normalize().multiplyScalar(distance));
    camera.near = distance / 20;
    camera.far = distance * 4;
    camera.lookAt(sphere.center);
    camera.updateProjectionMatrix();
    const entry = recommended(state.tags);
    document.getElementById('tag').textContent =
      `Θ = ${state.tags.theta}, domain ${state.tags.domain}, recommended degree ${entry.degree}\n` +
      `P(d) coefficients ${JSON.stringify(entry.coefficients)}\n` +
      `float32 bound of |1 - |N| P(|N|²)|: ${entry.max_rel_error_f32}\n\n` + fastNormalizeGLSL(entry.coefficients);
    const check = state.check;
    const verdict = document.getElementById('check');
    verdict.textContent = check.low >= check.theta
      ? `tag true in mesh space: min cos φ ${check.low.toPrecision(9)} ≥ Θ (float32 reader)`
      : `tag FALSE: Θ = ${check.theta}, measured ${check.low.toPrecision(9)} (${check.below} triangles below): refine this file again`;
    verdict.className = check.low >= check.theta ? '' : 'error';
    status.textContent = `${state.meshes.length} tagged mesh(es)` +
      (state.mixer ? `, playing ${state.animations.length} animation(s)` : '');
    setMode(state.mode);
    window.meshprepExample.ready = true;
  }

  // Render in `mode` ("exact" or "fast") and return the RGBA bytes of the framebuffer.
  function renderPixels(mode) {
    for (const m of state.meshes) m.object.material = m[mode];
    renderer.render(scene, camera);
    const gl = renderer.getContext();
    const pixels = new Uint8Array(canvas.width * canvas.height * 4);
    gl.readPixels(0, 0, canvas.width, canvas.height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    return pixels;
  }

  function difference() {
    const exact = renderPixels('exact');
    const fast = renderPixels('fast');
    const context = differenceCanvas.getContext('2d');
    const image = context.createImageData(canvas.width, canvas.height);
    let max = 0;
    for (let y = 0; y < canvas.height; y++) {
      for (let x = 0; x < canvas.width; x++) {
        const from = 4 * ((canvas.height - 1 - y) * canvas.width + x); // GL rows start at the bottom
        const to = 4 * (y * canvas.width + x);
        for (let k = 0; k < 3; k++) {
          const delta = Math.abs(fast[from + k] - exact[from + k]);
          max = Math.max(max, delta);
          image.data[to + k] = Math.min(255, GAIN * delta);
        }
        image.data[to + 3] = 255;
      }
    }
    context.putImageData(image, 0, 0);
    return max;
  }

  function setMode(mode) {
    state.mode = mode;
    differenceCanvas.hidden = mode !== 'difference';
    if (!state.meshes.length) return;
    if (mode === 'difference') {
      const max = difference();
      status.textContent = `largest difference fast − exact: ${max} of 255 levels (shown ×${GAIN})`;
    } else {
      renderPixels(mode);
    }
  }

  function fail(error) {
    status.textContent = String(error.message || error);
    status.className = 'error';
    console.error(error);
  }

  const loader = new THREE.GLTFLoader();
  // Compressed glTF: the meshopt and Draco decoders, vendored beside this page.
  loader.setMeshoptDecoder(window.MeshoptDecoder);
  loader.setDRACOLoader(new THREE.DRACOLoader().setDecoderPath('vendor/draco/'));
  // Animations play on their own clock; the exact/fast comparison renders one frozen pose.
  renderer.setAnimationLoop(() => {
    if (!state.mixer || state.paused || !state.meshes.length) return;
    state.mixer.update(clock.getDelta());
    renderPixels(state.mode === 'difference' ? 'exact' : state.mode);
  });
  document.getElementById('file').addEventListener('change', (event) => {
    const file = event.target.files[0];
    if (!file) return;
    file.arrayBuffer().then((buffer) => loader.parse(buffer, '', (gltf) => {
      try { show(gltf); } catch (error) { fail(error); }
    }, fail));
  });
  document.querySelectorAll('input[name=mode]').forEach((radio) => {
    radio.addEventListener('change', () => setMode(radio.value));
  });
  const toBase64 = (bytes) => {
    let text = '';
    for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
    return btoa(text);
  };
  window.meshprepExample = {
    ready: false,
    tags: () => state.tags,
    pixels: (mode) => toBase64(renderPixels(mode)),
    size: () => [canvas.width, canvas.height],
    check: () => state.check,
    animations: () => state.animations || [],
    time: () => (state.mixer ? state.mixer.time : null),
    pause: () => { state.paused = true; },
  };
  const model = new URLSearchParams(location.search).get('model');
  if (model) {
    loader.load(model, (gltf) => { try { show(gltf); } catch (error) { fail(error); } }, undefined, fail);
  }
})();
