"""The viewer page: HTML, CSS and the JavaScript that drives three.js.

Placeholders (``@NAME@``) are filled by :func:`phorhum_cli.view.html.build_page`; everything
the page needs is inlined, so it makes no request at view time (it works from ``file://``).
The page records every error (``window.onerror``, unhandled rejections, ``console.error``)
into ``#errors`` and sets ``<html data-viewer="ready">`` after its first frame, so a test
(or a person) can tell a working page from a broken one.
"""

BACKGROUND = "#eef0f2"
"""Canvas clear colour; tests count the pixels of the canvas that differ from it."""

PAGE = """<!DOCTYPE html>
<html lang="en" data-viewer="loading">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>phorhum: @TITLE@</title>
<script>
// Installed before anything else runs, so errors in the vendored scripts are caught too.
window.viewerErrors = [];
(function () {
  function report(msg) {
    window.viewerErrors.push(String(msg));
    var el = document.getElementById('errors');
    if (el) { el.textContent = window.viewerErrors.join('\\n'); el.hidden = false; }
    document.documentElement.setAttribute('data-viewer-errors', String(window.viewerErrors.length));
  }
  window.viewerReport = report;
  window.addEventListener('error', function (e) { report(e.message || e); });
  window.addEventListener('unhandledrejection', function (e) { report(e.reason && (e.reason.stack || e.reason)); });
  var consoleError = console.error;
  console.error = function () {
    report(Array.prototype.map.call(arguments, String).join(' '));
    consoleError.apply(console, arguments);
  };
})();
</script>
<style>
  html, body { margin: 0; height: 100%; }
  body { display: flex; font: 14px/1.4 system-ui, sans-serif; color: #222; background: #fff; }
  aside { flex: 0 0 30%; max-width: 380px; padding: 14px; box-sizing: border-box;
          display: flex; flex-direction: column; gap: 10px; border-right: 1px solid #ddd;
          overflow-y: auto; overflow-x: hidden; }
  aside h1 { font-size: 16px; margin: 0; word-break: break-all; }
  aside img { width: 100%; box-sizing: border-box; border: 1px solid #ccc; background: #fff; }
  aside .missing { padding: 30px 10px; text-align: center; color: #888; border: 1px dashed #bbb; }
  aside p { margin: 0; color: #555; }
  main { flex: 1 1 auto; position: relative; min-width: 0; background: @BACKGROUND@; }
  #view { position: absolute; inset: 0; width: 100%; height: 100%; display: block; }
  #modes { position: absolute; top: 10px; left: 10px; padding: 6px 10px; border-radius: 6px;
           background: rgba(255, 255, 255, 0.88); box-shadow: 0 1px 3px rgba(0, 0, 0, 0.2); }
  #modes label { margin-right: 10px; cursor: pointer; user-select: none; }
  #hint { position: absolute; bottom: 8px; right: 12px; color: #666; font-size: 12px; }
  #errors { position: absolute; left: 10px; right: 10px; bottom: 30px; margin: 0; padding: 8px;
            white-space: pre-wrap; background: #fee; color: #900; border: 1px solid #d99; }
</style>
</head>
<body>
<aside>
  <h1>@TITLE@</h1>
  @PHOTO@
  <p>@INFO@</p>
</aside>
<main>
  <canvas id="view"></canvas>
  <div id="modes">@MODES@</div>
  <div id="hint">drag: orbit &middot; wheel: zoom &middot; right-drag: pan</div>
  <pre id="errors" hidden></pre>
</main>
@VENDOR@
@MESHES@
<script>
(function () {
  'use strict';
  var BACKGROUND = '@BACKGROUND@';
  function $(id) { return document.getElementById(id); }
  function bytes(id) {  // base64 text of a <script type="application/octet-stream"> -> ArrayBuffer
    var bin = atob($(id).textContent.replace(/\\s+/g, ''));
    var out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out.buffer;
  }
  function load(id) {
    return new Promise(function (resolve, reject) {
      new THREE.GLTFLoader().parse(bytes(id), '', function (gltf) { resolve(gltf.scene); }, reject);
    });
  }
  function meshesOf(root) {
    var out = [];
    if (root) root.traverse(function (o) { if (o.isMesh) out.push(o); });
    return out;
  }

  var canvas = $('view');
  var renderer = new THREE.WebGLRenderer({ canvas: canvas, antialias: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setClearColor(new THREE.Color(BACKGROUND), 1);
  var scene = new THREE.Scene();
  var camera = new THREE.PerspectiveCamera(30, 1, 0.01, 100);
  scene.add(camera);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x555555, 0.55));
  var headlight = new THREE.DirectionalLight(0xffffff, 0.75);  // follows the camera
  headlight.position.set(0.3, 0.6, 1);
  camera.add(headlight);
  var controls = new THREE.OrbitControls(camera, canvas);
  var modes = {};  // name -> [[mesh, material], ...]

  function render() { renderer.render(scene, camera); }
  controls.addEventListener('change', render);  // draw on demand: software GL is slow

  function resize() {
    var w = Math.max(1, canvas.clientWidth), h = Math.max(1, canvas.clientHeight);
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    render();
  }

  function setMode(name) {
    if (!modes[name]) return;
    Object.keys(modes).forEach(function (m) {
      modes[m].forEach(function (pair) { pair[0].visible = false; });
    });
    modes[name].forEach(function (pair) { pair[0].visible = true; pair[0].material = pair[1]; });
    var input = document.querySelector('#modes input[value="' + name + '"]');
    if (input) input.checked = true;
    document.documentElement.setAttribute('data-mode', name);
    render();
  }
  window.viewerSetMode = setMode;

  function frame(root) {  // look at the person's front (+z in the Y-up result frame)
    var box = new THREE.Box3().setFromObject(root);
    var size = box.getSize(new THREE.Vector3()), centre = box.getCenter(new THREE.Vector3());
    var half = Math.max(size.y, size.x / Math.max(camera.aspect, 1e-3)) / 2;
    var dist = 1.25 * half / Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2) + size.z / 2;
    camera.position.set(centre.x, centre.y, centre.z + dist);
    camera.near = dist / 100;
    camera.far = dist * 100;
    camera.updateProjectionMatrix();
    controls.target.copy(centre);
    controls.update();
  }

  // Stored colours are shown as they are (linear output, linear textures), like the preview PNGs.
  function unlit(mesh) {
    var src = mesh.material, map = src && src.map;
    if (map) { map.encoding = THREE.LinearEncoding; map.needsUpdate = true; }
    return new THREE.MeshBasicMaterial({ map: map || null, vertexColors: !!mesh.geometry.attributes.color });
  }
  function lit(mesh) {
    var src = mesh.material, map = src && src.map;
    return new THREE.MeshLambertMaterial({ map: map || null, vertexColors: !!mesh.geometry.attributes.color });
  }
  var normalMaterial = new THREE.MeshNormalMaterial();

  var ids = ['mesh-albedo', 'mesh-shaded'].filter(function (id) { return $(id); });
  Promise.all(ids.map(load)).then(function (roots) {
    var albedo = roots[ids.indexOf('mesh-albedo')] || null;
    var shaded = roots[ids.indexOf('mesh-shaded')] || null;
    roots.forEach(function (r) { scene.add(r); });
    meshesOf(shaded || albedo).forEach(function (m) {
      if (!m.geometry.attributes.normal) m.geometry.computeVertexNormals();
    });
    var base = albedo || shaded;
    modes.albedo = meshesOf(base).map(function (m) { return [m, unlit(m)]; });
    // shaded: the network's a * s(n, l) in vertex colours; without it, albedo under a headlight
    modes.shaded = shaded ? meshesOf(shaded).map(function (m) { return [m, unlit(m)]; })
                          : meshesOf(albedo).map(function (m) { return [m, lit(m)]; });
    modes.normals = meshesOf(shaded || albedo).map(function (m) { return [m, normalMaterial]; });
    resize();
    frame(base);
    setMode('albedo');
    document.querySelectorAll('#modes input').forEach(function (input) {
      input.addEventListener('change', function () { if (input.checked) setMode(input.value); });
    });
    new ResizeObserver(resize).observe(canvas);
    document.documentElement.setAttribute('data-viewer', 'ready');
  }).catch(function (err) {
    window.viewerReport('could not load the mesh: ' + (err && (err.stack || err.message) || err));
    document.documentElement.setAttribute('data-viewer', 'failed');
  });
})();
</script>
</body>
</html>
"""
