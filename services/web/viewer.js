// The viewer's behaviour: fetch the scene list, show the scene named in ?scene= (or the first)
// with the object in ?object= picked,
// load its scene.glb with three.js, and keep the object list, the picked object's metadata and
// the 3D view in step. When the 3D view has drawn, #view gets data-state="ready" and
// data-nonblank="true|false" (whether any pixel differs from the background), which the browser
// test reads.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const BACKGROUND = 0xc0c6cf;
const el = (tag, attrs = {}, ...children) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  for (const c of children) e.append(c);
  return e;
};
const sceneUrl = (scene, file) => `/scenes/${scene.id}/${file}`;

async function main() {
  const scenes = await (await fetch('/api/scenes')).json();
  const wanted = new URLSearchParams(location.search).get('scene');
  const current = scenes.find((s) => s.id === wanted) || scenes[0];
  const nav = document.getElementById('scenes');
  for (const s of scenes) {
    const fidelity = s.fidelity ? ` · rot ${(100 * s.fidelity.rotation_auc_60).toFixed(0)} %` : '';
    nav.append(el('a', { href: `?scene=${encodeURIComponent(s.id)}`, class: s === current ? 'current' : '', 'data-scene': s.id },
      el('img', { src: sceneUrl(s, 'guide.png'), alt: '', loading: 'lazy' }),
      el('div', {}, el('div', {}, s.prompt || s.job_id), el('div', { class: 'meta' }, `${s.objects} objects · seed ${s.seed}${fidelity}`))));
  }
  if (!current) return;
  document.getElementById('title').textContent = current.prompt || current.job_id;
  const pictures = document.getElementById('pictures');
  for (const [file, caption] of [['guide.png', 'guide'], ['result.png', 'result'], ['result_unrefined.png', 'before refinement']]) {
    if (current.files.includes(file)) {
      pictures.append(el('figure', {}, el('img', { src: sceneUrl(current, file), alt: caption }), el('figcaption', {}, caption)));
    }
  }
  const layout = await (await fetch(sceneUrl(current, 'layout.json'))).json();
  listObjects(layout);
  if (current.files.includes('scene.glb')) await show3d(current, layout);
  const object = new URLSearchParams(location.search).get('object');
  if (object) pick(object);
}

/// The support tree as nested lists, each entry clickable.
function listObjects(layout) {
  const children = new Map();
  const ids = new Set(layout.objects.map((o) => o.id));
  for (const o of layout.objects) {
    const parent = o.parent && ids.has(o.parent) ? o.parent : null;
    if (!children.has(parent)) children.set(parent, []);
    children.get(parent).push(o);
  }
  const build = (parent, list) => {
    for (const o of children.get(parent) || []) {
      const li = el('li', { 'data-object': o.id }, el('span', {}, `${o.id} — ${o.category} (${o.asset_id}, ${o.relation})`));
      li.firstChild.addEventListener('click', () => pick(o.id));
      if (children.has(o.id)) {
        const sub = el('ul');
        build(o.id, sub);
        li.append(sub);
      }
      list.append(li);
    }
  };
  build(null, document.getElementById('objects'));
}

let picked = null;
const byId = new Map();

function pick(id) {
  picked = id;
  for (const li of document.querySelectorAll('#objects li')) li.classList.toggle('picked', li.dataset.object === id);
  const node = byId.get(id);
  const info = document.getElementById('picked');
  info.replaceChildren(el('h2', {}, id), el('pre', {}, JSON.stringify(node ? node.userData : {}, null, 1)));
}

async function show3d(scene, layout) {
  const view = document.getElementById('view');
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(view.clientWidth, view.clientHeight, false);
  renderer.setClearColor(BACKGROUND);
  view.append(renderer.domElement);
  const world = new THREE.Scene();
  world.add(new THREE.HemisphereLight(0xffffff, 0x606060, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(3, 8, 4);
  world.add(sun);
  const gltf = await new GLTFLoader().loadAsync(sceneUrl(scene, 'scene.glb'));
  world.add(gltf.scene);
  gltf.scene.traverse((o) => { if (o.userData && o.userData.object_id) byId.set(o.userData.object_id, o); });
  // Start from the guide camera (the node in the scene: gltf.cameras holds unplaced copies),
  // orbit around the middle of the room.
  let guideCam = null;
  gltf.scene.updateMatrixWorld(true);
  gltf.scene.traverse((o) => { if (o.isCamera && !guideCam) guideCam = o; });
  const camera = new THREE.PerspectiveCamera(guideCam ? guideCam.fov : 50, view.clientWidth / view.clientHeight, 0.05, 60);
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const centre = box.getCenter(new THREE.Vector3());
  if (guideCam) {
    view.dataset.camera = 'guide';
    guideCam.getWorldPosition(camera.position);
    camera.quaternion.copy(guideCam.getWorldQuaternion(new THREE.Quaternion()));
  } else {
    camera.position.copy(centre).add(new THREE.Vector3(0, box.getSize(new THREE.Vector3()).length() * 0.6, 0.1));
  }
  // The target before the controls exist: their constructor turns the camera to the origin.
  const forward = new THREE.Vector3(0, 0, -1).applyQuaternion(camera.quaternion);
  const target = camera.position.clone().addScaledVector(forward, camera.position.distanceTo(centre));
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.copy(target);
  controls.update();
  const raycaster = new THREE.Raycaster();
  renderer.domElement.addEventListener('click', (event) => {
    const r = renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((event.clientX - r.left) / r.width) * 2 - 1, -((event.clientY - r.top) / r.height) * 2 + 1);
    raycaster.setFromCamera(ndc, camera);
    for (const hit of raycaster.intersectObject(gltf.scene, true)) {
      let o = hit.object;
      while (o && !(o.userData && o.userData.object_id)) o = o.parent;
      if (o) { pick(o.userData.object_id); break; }
    }
  });
  const draw = () => renderer.render(world, camera);
  controls.addEventListener('change', draw);
  // Fill the panel as the page settles (pictures load after the canvas is made).
  new ResizeObserver(() => {
    renderer.setSize(view.clientWidth, view.clientHeight, false);
    camera.aspect = view.clientWidth / Math.max(1, view.clientHeight);
    camera.updateProjectionMatrix();
    draw();
  }).observe(view);
  draw();
  view.dataset.nonblank = String(nonBlank(renderer));
  view.dataset.objects = String(byId.size);
  view.dataset.state = 'ready';
}

/// Whether the drawn frame shows anything but the background.
function nonBlank(renderer) {
  const gl = renderer.getContext();
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
  const pixels = new Uint8Array(w * h * 4);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
  const [r, g, b] = [(BACKGROUND >> 16) & 255, (BACKGROUND >> 8) & 255, BACKGROUND & 255];
  let differing = 0;
  for (let i = 0; i < pixels.length; i += 4) {
    if (Math.abs(pixels[i] - r) + Math.abs(pixels[i + 1] - g) + Math.abs(pixels[i + 2] - b) > 12) differing++;
  }
  return differing > 0.05 * w * h;
}

main().catch((e) => {
  document.getElementById('view').dataset.state = 'error';
  document.getElementById('view').dataset.error = String(e);
  console.error(e);
});
