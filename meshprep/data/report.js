// The meshprep report page: draws the meshes of #meshprep-data with three.js (window.THREE),
// coloured per triangle by cos φ, and highlights the triangles failing the selected Θ.
(function () {
  'use strict';
  const data = JSON.parse(document.getElementById('meshprep-data').textContent);
  const stops = data.scale.stops.map((c) => c.map((v) => v / 255));
  const highlight = data.highlight.map((v) => v / 255);
  const background = [0.96, 0.96, 0.96];

  function bytes(text) {
    if (Uint8Array.fromBase64) return Uint8Array.fromBase64(text);
    const raw = atob(text);
    const out = new Uint8Array(raw.length);
    for (let i = 0; i < raw.length; i++) out[i] = raw.charCodeAt(i);
    return out;
  }
  const floats = (text) => new Float32Array(bytes(text).buffer);

  // The same piecewise-linear scale as meshprep.report._colour, over [scale.low, 1].
  function colour(cos, out, offset) {
    let t = (cos - data.scale.low) / (1 - data.scale.low);
    t = Math.min(Math.max(t, 0), 1) * (stops.length - 1);
    const i = Math.min(Math.floor(t), stops.length - 2);
    const f = t - i;
    for (let k = 0; k < 3; k++) out[offset + k] = stops[i][k] + f * (stops[i + 1][k] - stops[i][k]);
  }

  // The scale sampled finely enough that neighbouring entries differ by under one 8-bit level.
  const LUT_SIZE = 1024;
  const lut = new Float32Array(3 * LUT_SIZE);
  for (let i = 0; i < LUT_SIZE; i++) colour(data.scale.low + (1 - data.scale.low) * i / (LUT_SIZE - 1), lut, 3 * i);

  const canvas = document.getElementById('view');
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  // Linear output: a pixel is the triangle's colour times its lighting, so the legend's
  // colours can be recognised on screen.
  renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
  const scene = new THREE.Scene();
  scene.background = new THREE.Color().setRGB(...background, THREE.LinearSRGBColorSpace);
  const camera = new THREE.PerspectiveCamera(35, 1, 0.01, 100);
  // Lighting between 0.55 and 1 of the colour: ambient plus a headlight (three's Lambert
  // divides by π).
  scene.add(new THREE.AmbientLight(0xffffff, 0.55 * Math.PI));
  const headlight = new THREE.DirectionalLight(0xffffff, 0.45 * Math.PI);
  headlight.position.set(0, 0, 1);
  camera.add(headlight);
  camera.add(headlight.target);
  headlight.target.position.set(0, 0, -1);
  scene.add(camera);
  const controls = new THREE.OrbitControls(camera, canvas);

  // One drawable per mesh and view: non-indexed triangles, so each has its own colour.
  function drawable(mesh) {
    const positions = floats(mesh.positions);
    const normals = floats(mesh.normals);
    const indices = new Uint32Array(bytes(mesh.indices).buffer);
    const count = indices.length / 3;
    const pos = new Float32Array(count * 9);
    const nor = new Float32Array(count * 9);
    for (let c = 0; c < count * 3; c++) {
      const v = 3 * indices[c];
      for (let k = 0; k < 3; k++) {
        pos[3 * c + k] = positions[v + k];
        nor[3 * c + k] = normals[v + k];
      }
    }
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', new THREE.BufferAttribute(pos, 3));
    geometry.setAttribute('normal', new THREE.BufferAttribute(nor, 3));
    geometry.setAttribute('color', new THREE.BufferAttribute(new Float32Array(count * 9), 3));
    const material = new THREE.MeshLambertMaterial({
      vertexColors: true, side: THREE.DoubleSide,
      polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1,
    });
    const group = new THREE.Group();
    group.add(new THREE.Mesh(geometry, material));
    const item = {
      mesh, group, geometry, cos: floats(mesh.cos), levels: bytes(mesh.levels), count,
      isNew: mesh.isNew ? bytes(mesh.isNew) : null, edges: null,
    };
    if (item.isNew) {
      const lines = [];
      for (let f = 0; f < count; f++) {
        if (!item.isNew[f]) continue;
        for (const [a, b] of [[0, 1], [1, 2], [2, 0]]) {
          for (const k of [a, b]) lines.push(pos[9 * f + 3 * k], pos[9 * f + 3 * k + 1], pos[9 * f + 3 * k + 2]);
        }
      }
      const edges = new THREE.BufferGeometry();
      edges.setAttribute('position', new THREE.BufferAttribute(new Float32Array(lines), 3));
      item.edges = new THREE.LineSegments(edges, new THREE.LineBasicMaterial({ color: 0x000000 }));
      group.add(item.edges);
    }
    return item;
  }

  const views = {};
  for (const [name, meshes] of Object.entries(data.views)) {
    views[name] = meshes.map(drawable);
    for (const item of views[name]) scene.add(item.group);
  }
  let current = 'input';
  const visible = views.input.map(() => true);
  const select = document.getElementById('theta');
  select.add(new Option('none', '-1'));
  data.thetaKeys.forEach((key, i) => select.add(new Option(key, String(i))));
  // start on the --refine Θ, else on the strictest
  const start = data.thetas.indexOf(data.refineTheta);
  select.value = String(start >= 0 ? start : data.thetas.length - 1);

  function recolour() {
    const index = Number(select.value);
    const scale = (LUT_SIZE - 1) / (1 - data.scale.low);
    let failing = 0;
    let faces = 0;
    for (const item of views[current]) {
      const colours = item.geometry.getAttribute('color');
      const out = colours.array;
      for (let f = 0; f < item.count; f++) {
        let rgb = highlight;
        let at = 0;
        if (index < 0 || item.levels[f] > index) {
          rgb = lut;
          at = 3 * Math.min(Math.max(Math.round((item.cos[f] - data.scale.low) * scale), 0), LUT_SIZE - 1);
        }
        for (let k = 0; k < 9; k++) out[9 * f + k] = rgb[at + k % 3];
      }
      colours.needsUpdate = true;
    }
    views[current].forEach((item, i) => {
      if (!visible[i]) return;
      faces += item.mesh.facesTotal;
      if (index >= 0) failing += item.mesh.failing[index];
    });
    const text = index < 0 ? 'none selected' :
      `${failing.toLocaleString('en')} of ${faces.toLocaleString('en')} faces ` +
      `(${(100 * failing / Math.max(faces, 1)).toFixed(2)} %) below Θ = ${data.thetaKeys[index]}`;
    document.getElementById('highlight-count').textContent = text;
    document.getElementById('highlight-count').dataset.count = String(index < 0 ? 0 : failing);
    document.querySelectorAll('#failing tr[data-theta]').forEach((row) => {
      row.classList.toggle('selected', row.dataset.theta === data.thetaKeys[index]);
    });
    meshList();
    draw();
  }

  function meshList() {
    const box = document.getElementById('meshes');
    box.textContent = '';
    if (views.input.length < 2) return;
    const index = Number(select.value);
    views[current].forEach((item, i) => {
      const label = document.createElement('label');
      const check = document.createElement('input');
      check.type = 'checkbox';
      check.checked = visible[i];
      check.addEventListener('change', () => { visible[i] = check.checked; show(); recolour(); });
      label.append(check, ` ${item.mesh.name || '(unnamed)'}: ${item.mesh.facesTotal.toLocaleString('en')} faces` +
        (index >= 0 ? `, ${item.mesh.failing[index].toLocaleString('en')} failing` : ''));
      box.append(label, document.createElement('br'));
    });
  }

  function show() {
    for (const [name, items] of Object.entries(views)) {
      items.forEach((item, i) => { item.group.visible = name === current && visible[i]; });
    }
    const marking = document.getElementById('mark-new');
    for (const item of views[current]) if (item.edges) item.edges.visible = marking ? marking.checked : false;
  }

  function fit() {
    const box = new THREE.Box3();
    views[current].forEach((item, i) => { if (visible[i]) box.expandByObject(item.group); });
    if (box.isEmpty()) return;
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    const distance = sphere.radius / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2)) * 1.05;
    const direction = camera.position.clone().sub(controls.target);
    if (direction.lengthSq() === 0) direction.set(0.4, 0.3, 1);
    camera.position.copy(sphere.center).add(direction.normalize().multiplyScalar(distance));
    camera.near = distance / 100;
    camera.far = distance * 10;
    camera.updateProjectionMatrix();
    controls.target.copy(sphere.center);
    controls.update();
    draw();
  }

  function resize() {
    const width = canvas.clientWidth;
    const height = canvas.clientHeight;
    renderer.setPixelRatio(window.devicePixelRatio);
    renderer.setSize(width, height, false);
    camera.aspect = width / Math.max(height, 1);
    camera.updateProjectionMatrix();
    draw();
  }

  let starting = true; // draw once when everything is set up, not after each step
  function draw() { if (!starting) renderer.render(scene, camera); }

  function legend() {
    const bar = document.getElementById('legend-bar');
    const context = bar.getContext('2d');
    const rgb = [0, 0, 0];
    for (let x = 0; x < bar.width; x++) {
      colour(data.scale.low + (1 - data.scale.low) * x / (bar.width - 1), rgb, 0);
      context.fillStyle = `rgb(${rgb.map((v) => Math.round(255 * v)).join(',')})`;
      context.fillRect(x, 0, 1, bar.height);
    }
    const ticks = document.getElementById('legend-ticks');
    for (let i = 0; i <= 4; i++) {
      const span = document.createElement('span');
      span.textContent = (data.scale.low + (1 - data.scale.low) * i / 4).toFixed(2);
      ticks.append(span);
    }
    document.getElementById('legend-highlight').style.background = `rgb(${data.highlight.join(',')})`;
  }

  function viewSwitch() {
    if (!views.refined) return;
    const box = document.getElementById('views');
    for (const [name, text] of [['input', 'input'], ['refined', data.afterLabel]]) {
      const label = document.createElement('label');
      const radio = document.createElement('input');
      radio.type = 'radio';
      radio.name = 'view';
      radio.value = name;
      radio.checked = name === current;
      radio.addEventListener('change', () => { current = name; show(); recolour(); });
      label.append(radio, ' ' + text);
      box.append(label);
    }
    const label = document.createElement('label');
    const check = document.createElement('input');
    check.type = 'checkbox';
    check.id = 'mark-new';
    check.checked = true;
    check.addEventListener('change', () => { show(); draw(); });
    const added = views.refined.reduce((sum, item) => sum + item.mesh.newTotal, 0);
    label.append(check, ` outline the ${added.toLocaleString('en')} ${data.newLabel} triangles`);
    box.append(label);
    document.getElementById('legend-new').textContent = `— black outline: ${data.newLabel} triangle (${data.afterLabel})`;
  }

  legend();
  viewSwitch();
  select.addEventListener('change', recolour);
  document.getElementById('fit').addEventListener('click', fit);
  controls.addEventListener('change', draw);
  window.addEventListener('resize', resize);
  show();
  resize();
  recolour();
  fit();
  starting = false;
  draw();
  window.meshprepReport = { ready: true, select: (index) => { select.value = String(index); recolour(); } };
})();
