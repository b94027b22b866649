// hdrig viewer: the captured probe lighting a mirror and a diffuse sphere, in WebGL2.
//
// Passes per frame (rig/viewer/reference.py defines the same frame on the CPU):
//   scene    exposure-scaled radiance into a float target: the environment over the whole
//            view, then the two spheres over their screen rectangles
//   pyramid  K levels of (bright pass, retinex luminance): down, blur x, blur y; then
//            collapsed coarsest-first into (bloom, log surround)   [bloom > 0 or retinex]
//   final    bloom added, one tone-mapping operator, the sRGB curve, to the canvas
// Float targets and textures are RGBA32F where float32 can be filtered
// (OES_texture_float_linear), else RGBA16F (#buffers=16 forces it). Everything the page
// needs is inside it: no network. Test and benchmark hook: window.hdrig.
'use strict';
(() => {
  const $ = (id) => document.getElementById(id);
  const SCENE = JSON.parse($('hdrig-scene').textContent);
  const DEFAULTS = SCENE.defaults;
  const OPS = ['linear', 'scurve', 'retinex', 'reinhard'];
  const OP_NAMES = {
    linear: 'linear', scurve: 'S-curve', retinex: 'retinex (Rahman)', reinhard: 'Reinhard global',
  };
  const OP_KEYS = { KeyV: 'linear', KeyB: 'scurve', KeyN: 'retinex', KeyM: 'reinhard' };
  const KEY_OF = { linear: 'V', scurve: 'B', retinex: 'N', reinhard: 'M' };
  const MOVE_KEYS = new Set(['KeyW', 'KeyA', 'KeyS', 'KeyD']);
  const EV_STEP = 1 / 3;
  const SPEED = 1.5; // scene units per second (Shift: 4x)
  const HALF_ONE = 0x3c00;

  const hook = { ready: false, errors: [], notes: SCENE.notes.slice(), benchResult: null };
  window.hdrig = hook;

  function fatal(message) {
    const box = $('error');
    box.textContent = message;
    box.hidden = false;
    hook.errors.push(message);
    console.error('hdrig viewer: ' + message);
  }

  function note(message) {
    hook.notes.push(message);
    showNotes();
  }

  function showNotes() {
    const box = $('note');
    box.textContent = hook.notes.join(' · ');
    box.hidden = hook.notes.length === 0;
  }

  // ------------------------------------------------------------------ state and hash
  const clone = (s) => JSON.parse(JSON.stringify(s));
  let state = clone(DEFAULTS);
  const LIMITS = {
    fov: [10, 120], pitch: [-89.9, 89.9], bloom: [0, 100], albedo: [0, 1], f0: [0, 1],
    sigma: [1e-4, 1e4], n: [0.05, 16], white: [1e-3, 1e6], ev: [-64, 64],
    threshold: [-16, 32], gain: [0, 100], offset: [-10, 10],
  };

  function clean(key, value) {
    const ref = DEFAULTS[key];
    if (Array.isArray(ref)) {
      const parts = (Array.isArray(value) ? value : String(value).split(',')).map(Number);
      if (parts.length !== ref.length || !parts.every(Number.isFinite)) return undefined;
      if (ref.length === 4 && !(parts[3] > 0)) return undefined;
      if (key === 'surrounds' && !(parts.every((v) => v >= 0) && parts.some((v) => v > 0))) {
        return undefined;
      }
      return parts;
    }
    if (typeof ref === 'boolean') {
      if (typeof value === 'boolean') return value;
      return ['1', 'true', 'on', 'yes'].includes(String(value).toLowerCase());
    }
    if (typeof ref === 'number') {
      const v = Number(value);
      if (!Number.isFinite(v)) return undefined;
      const lim = LIMITS[key];
      return lim ? Math.min(lim[1], Math.max(lim[0], v)) : v;
    }
    if (key === 'op') return OPS.includes(value) ? value : undefined;
    if (key === 'irradiance') return value === 'cube' || value === 'sh9' ? value : undefined;
    return undefined;
  }

  function apply(partial) {
    const rejected = [];
    for (const [key, value] of Object.entries(partial)) {
      if (!(key in DEFAULTS)) { rejected.push(key); continue; }
      const v = clean(key, value);
      if (v === undefined) rejected.push(key); else state[key] = v;
    }
    return rejected;
  }

  const fmt = (v) => String(Math.round(v * 1e4) / 1e4);

  function toHash(s) {
    const parts = [];
    for (const key of Object.keys(DEFAULTS)) {
      let v = s[key];
      if (Array.isArray(v)) v = v.map(fmt).join(',');
      else if (typeof v === 'number') v = fmt(v);
      else if (typeof v === 'boolean') v = v ? '1' : '0';
      parts.push(key + '=' + encodeURIComponent(v));
    }
    return '#' + parts.join('&');
  }

  const PAGE_KEYS = new Set(['bench', 'floor', 'size', 'buffers']);

  function parseHash(hash) {
    const look = {};
    const page = {};
    for (const part of hash.replace(/^#/, '').split('&')) {
      if (!part) continue;
      const i = part.indexOf('=');
      const key = decodeURIComponent(i < 0 ? part : part.slice(0, i));
      const value = i < 0 ? '' : decodeURIComponent(part.slice(i + 1));
      if (PAGE_KEYS.has(key)) page[key] = value; else look[key] = value;
    }
    return { look, page };
  }

  let hashTimer = 0;
  let lastHash = '';
  function scheduleHash() {
    clearTimeout(hashTimer);
    hashTimer = setTimeout(writeHash, 200);
  }
  function writeHash() {
    const { page } = parseHash(location.hash);
    let h = toHash(state);
    for (const [k, v] of Object.entries(page)) h += '&' + k + '=' + encodeURIComponent(v);
    lastHash = h;
    if (location.hash !== h) history.replaceState(null, '', h);
  }

  // ------------------------------------------------------------------ WebGL setup
  const canvas = $('view');
  const gl = canvas.getContext('webgl2', {
    antialias: false, alpha: false, depth: false, stencil: false,
    premultipliedAlpha: false, preserveDrawingBuffer: false, powerPreference: 'high-performance',
  });
  if (!gl) {
    fatal('this viewer needs WebGL2, which this browser does not offer (try a current Chrome, '
      + 'Firefox or Safari, with hardware acceleration on)');
    return;
  }
  if (!gl.getExtension('EXT_color_buffer_float')) {
    fatal('this viewer needs float framebuffers (EXT_color_buffer_float), which this '
      + 'browser and GPU do not offer');
    return;
  }
  const timerExt = gl.getExtension('EXT_disjoint_timer_query_webgl2');
  // float32 textures and targets where they can be filtered (software renderers such as
  // SwiftShader read them several times faster than half floats); else RGBA16F
  const wantHalf = /(^|[#&])buffers=16(&|$)/.test(location.hash);
  const FLOAT32 = !wantHalf && !!gl.getExtension('OES_texture_float_linear');
  const FMT = FLOAT32 ? gl.RGBA32F : gl.RGBA16F;
  const debugInfo = gl.getExtension('WEBGL_debug_renderer_info');
  hook.info = {
    version: gl.getParameter(gl.VERSION),
    renderer: debugInfo ? gl.getParameter(debugInfo.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER),
    timer: !!timerExt,
    buffers: FLOAT32 ? 'RGBA32F' : 'RGBA16F',
  };

  function shaderSource(id) { return $(id).textContent; }
  const COMMON = shaderSource('glsl-common');

  function compile(type, source, name) {
    const s = gl.createShader(type);
    gl.shaderSource(s, source);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) {
      throw new Error(name + ' shader: ' + gl.getShaderInfoLog(s));
    }
    return s;
  }

  // one program per shader and set of #defines, compiled on first use: SwiftShader and
  // many GPUs run both sides of a branch, so dead operators and modes are compiled out
  const programs = {};
  function program(name, defines = {}, vert = 'fullscreen') {
    const key = name + JSON.stringify(defines) + vert;
    if (!programs[key]) programs[key] = link(name, defines, vert);
    return programs[key];
  }

  function link(name, defines, vert) {
    const head = Object.entries(defines).map(([k, v]) => '#define ' + k + ' ' + v + '\n').join('');
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER,
      '#version 300 es\n' + shaderSource('glsl-' + vert), vert));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER,
      '#version 300 es\n' + head + COMMON + '\n' + shaderSource('glsl-' + name), name));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) {
      throw new Error(name + ' program: ' + gl.getProgramInfoLog(p));
    }
    const u = {};
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) {
      const info = gl.getActiveUniform(p, i);
      const base = info.name.replace(/\[0\]$/, '');
      u[base] = gl.getUniformLocation(p, info.name);
    }
    return { p, u };
  }

  function bytes(id) {
    const bin = atob($(id).textContent.trim());
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }

  // half floats to float32, through a table of all 65536 codes (IEEE 754 binary16)
  let HALVES = null;
  function halfTable() {
    if (HALVES) return HALVES;
    HALVES = new Float32Array(65536);
    for (let h = 0; h < 65536; h++) {
      const e = (h >> 10) & 31;
      const m = h & 1023;
      const v = e === 0 ? m * 2 ** -24 : e === 31 ? (m ? NaN : Infinity) : 2 ** (e - 15) * (1 + m / 1024);
      HALVES[h] = h & 0x8000 ? -v : v;
    }
    return HALVES;
  }

  // half-float RGB faces (as the page stores them) to RGBA texels of FMT, alpha 1
  function cubeTexture(id, size, mipmaps) {
    const rgb = new Uint16Array(bytes(id).buffer);
    const per = size * size;
    if (rgb.length !== 6 * per * 3) throw new Error(id + ': expected ' + 6 * per * 3 + ' halves');
    const tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_CUBE_MAP, tex);
    const levels = mipmaps ? Math.floor(Math.log2(size)) + 1 : 1;
    gl.texStorage2D(gl.TEXTURE_CUBE_MAP, levels, FMT, size, size);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    const table = FLOAT32 ? halfTable() : null;
    const face = FLOAT32 ? new Float32Array(per * 4) : new Uint16Array(per * 4);
    const one = FLOAT32 ? 1 : HALF_ONE;
    for (let f = 0; f < 6; f++) {
      const base = f * per * 3;
      for (let i = 0; i < per; i++) {
        for (let c = 0; c < 3; c++) {
          const h = rgb[base + 3 * i + c];
          face[4 * i + c] = FLOAT32 ? table[h] : h;
        }
        face[4 * i + 3] = one;
      }
      gl.texSubImage2D(gl.TEXTURE_CUBE_MAP_POSITIVE_X + f, 0, 0, 0, size, size,
        gl.RGBA, FLOAT32 ? gl.FLOAT : gl.HALF_FLOAT, face);
    }
    if (mipmaps) gl.generateMipmap(gl.TEXTURE_CUBE_MAP);
    gl.texParameteri(gl.TEXTURE_CUBE_MAP, gl.TEXTURE_MIN_FILTER,
      mipmaps ? gl.LINEAR_MIPMAP_LINEAR : gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_CUBE_MAP, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
    for (const w of [gl.TEXTURE_WRAP_S, gl.TEXTURE_WRAP_T, gl.TEXTURE_WRAP_R]) {
      gl.texParameteri(gl.TEXTURE_CUBE_MAP, w, gl.CLAMP_TO_EDGE);
    }
    return tex;
  }

  const P = {
    background: (mips) => program('scene', { SPHERES: 0, MIPS: mips ? 1 : 0, IRR_SH9: 0, FRESNEL: 0 }),
    spheres: (s) => program('scene', {
      SPHERES: 1, MIPS: 1, IRR_SH9: s.irradiance === 'sh9' ? 1 : 0, FRESNEL: s.fresnel ? 1 : 0,
    }, 'rect'),
    down: (first) => program('down', { FIRST: first ? 1 : 0 }),
    blur: () => program('blur'),
    combine: () => program('combine'),
    final: (s, pyramid) => program('final', { OP: OPS.indexOf(s.op), PYRAMID: pyramid ? 1 : 0 }),
    floor: () => program('floor'),
  };
  let envTex;
  let irrTex;
  try {
    for (const op of OPS) P.final({ op }, true);
    P.background(true); P.background(false); P.spheres(state);
    P.down(true); P.down(false); P.blur(); P.combine(); P.floor();
    envTex = cubeTexture('hdrig-env', SCENE.env.size, true);
    irrTex = cubeTexture('hdrig-irr', SCENE.irradiance.size, false);
  } catch (err) {
    fatal('could not set up the renderer: ' + err.message);
    return;
  }
  const vao = gl.createVertexArray();
  // the environment read without its mip-maps (bilinear at level 0)
  const plainSampler = gl.createSampler();
  gl.samplerParameteri(plainSampler, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
  gl.samplerParameteri(plainSampler, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
  for (const w of [gl.TEXTURE_WRAP_S, gl.TEXTURE_WRAP_T, gl.TEXTURE_WRAP_R]) {
    gl.samplerParameteri(plainSampler, w, gl.CLAMP_TO_EDGE);
  }

  // ------------------------------------------------------------------ render targets
  function target(w, h) {
    const tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.texStorage2D(gl.TEXTURE_2D, 1, FMT, w, h);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    const fb = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, 0);
    const status = gl.checkFramebufferStatus(gl.FRAMEBUFFER);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    if (status !== gl.FRAMEBUFFER_COMPLETE) {
      throw new Error(hook.info.buffers + ' framebuffer incomplete (status 0x'
        + status.toString(16) + ')');
    }
    return { tex, fb, w, h };
  }

  // pipeline.tonemap.pyramid: default_levels, level_sizes, bloom_weights, retinex_weights
  function levelsFor(w, h) {
    return Math.min(10, Math.max(4, Math.floor(Math.log2(Math.max(w, h, 1))) - 3));
  }

  // Rahman's three surrounds at levels K-4, K-2, K weighed fine, middle, coarse (sum 1)
  function retinexWeights(K, surrounds) {
    const w = new Array(K + 1).fill(0);
    [Math.max(1, K - 4), Math.max(1, K - 2), K].forEach((k, i) => { w[k] += surrounds[i]; });
    const sum = w.reduce((a, b) => a + b, 0);
    return w.map((v) => v / sum);
  }

  let T = null; // { w, h, K, sizes, scene, A: [], B: [], bloomW }
  function ensureTargets(w, h) {
    if (T && T.w === w && T.h === h) return;
    if (T) {
      for (const t of [T.scene, ...T.A.slice(1), ...T.B.slice(1)]) {
        gl.deleteTexture(t.tex);
        gl.deleteFramebuffer(t.fb);
      }
    }
    const K = levelsFor(w, h);
    const sizes = [[w, h]];
    for (let k = 1; k <= K; k++) {
      const [pw, ph] = sizes[k - 1];
      sizes.push([Math.max(1, Math.floor(pw / 2)), Math.max(1, Math.floor(ph / 2))]);
    }
    const A = [null];
    const B = [null];
    for (let k = 1; k <= K; k++) {
      A.push(target(sizes[k][0], sizes[k][1]));
      B.push(target(sizes[k][0], sizes[k][1]));
    }
    const bloomW = new Array(K + 1).fill(1 / K);
    T = { w, h, K, sizes, scene: target(w, h), A, B, bloomW };
  }

  function bindTex(unit, kind, tex) {
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(kind, tex);
  }

  function pass(prog, t, w, h) {
    gl.bindFramebuffer(gl.FRAMEBUFFER, t ? t.fb : null);
    gl.viewport(0, 0, w, h);
    gl.useProgram(prog.p);
  }

  function basis(s) {
    const y = s.yaw * Math.PI / 180;
    const p = s.pitch * Math.PI / 180;
    const cy = Math.cos(y), sy = Math.sin(y), cp = Math.cos(p), sp = Math.sin(p);
    // R_y(yaw) R_x(pitch), column-major: right, up, back
    return [cy, 0, -sy, sy * sp, cp, cy * sp, sy * cp, -sp, cy * cp];
  }

  function sceneUniforms(u, s, W, H) {
    const gain = Math.pow(2, s.ev);
    const tanHalf = Math.tan(s.fov * Math.PI / 360);
    const diffuseGain = gain * s.albedo / Math.PI;
    gl.uniform2f(u.uSize, W, H);
    gl.uniform3fv(u.uEye, s.pos);
    gl.uniformMatrix3fv(u.uBasis, false, basis(s));
    gl.uniform1f(u.uTan, tanHalf);
    gl.uniform1f(u.uPixelAngle, 2 * tanHalf / H);
    bindTex(0, gl.TEXTURE_CUBE_MAP, envTex);
    gl.uniform1i(u.uEnv, 0);
    gl.uniform1f(u.uEnvGain, SCENE.env.scale * gain);
    gl.uniform1f(u.uEnvTexel, 2 / SCENE.env.size);
    gl.uniform1f(u.uEnvMaxLod, SCENE.env.max_lod);
    bindTex(1, gl.TEXTURE_CUBE_MAP, irrTex);
    gl.uniform1i(u.uIrr, 1);
    gl.uniform1f(u.uIrrGain, SCENE.irradiance.scale * diffuseGain);
    gl.uniform3fv(u.uSH, SCENE.sh9.map((v) => v * diffuseGain));
    gl.uniform4fv(u.uMirror, s.mirror);
    gl.uniform4fv(u.uMatte, s.matte);
    gl.uniform1f(u.uF0, s.f0);
  }

  // Conservative screen rectangle (NDC x0, y0, x1, y1) of a sphere: the bounding box of its
  // bounding cube's corners; the whole view when a corner is behind the camera; null
  // when it is off screen.
  function sphereRect(s, sphere, W, H) {
    const b = basis(s);
    const tanHalf = Math.tan(s.fov * Math.PI / 360);
    const aspect = W / H;
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    for (let i = 0; i < 8; i++) {
      const c = [0, 1, 2].map((k) => sphere[k] + sphere[3] * ((i >> k) & 1 ? 1 : -1) - s.pos[k]);
      const z = -(c[0] * b[6] + c[1] * b[7] + c[2] * b[8]);
      if (z < 1e-3) return [-1, -1, 1, 1];
      const x = (c[0] * b[0] + c[1] * b[1] + c[2] * b[2]) / (z * tanHalf * aspect);
      const y = (c[0] * b[3] + c[1] * b[4] + c[2] * b[5]) / (z * tanHalf);
      x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
    }
    const mx = 4 / W, my = 4 / H; // two pixels of margin
    x0 = Math.max(-1, x0 - mx); y0 = Math.max(-1, y0 - my);
    x1 = Math.min(1, x1 + mx); y1 = Math.min(1, y1 + my);
    return x0 < x1 && y0 < y1 ? [x0, y0, x1, y1] : null;
  }

  // hdrig.profile(n): the time of each pass group, each waited for (diagnostics only)
  let PROFILE = null;
  function mark(name) {
    if (!PROFILE) return;
    const fb = gl.getParameter(gl.FRAMEBUFFER_BINDING);
    if (fb) gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.FLOAT, new Float32Array(4));
    else gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
    const t = performance.now();
    PROFILE.push([name, t]);
  }
  function render() {
    mark('start');
    const W = canvas.width;
    const H = canvas.height;
    ensureTargets(W, H);
    const s = state;
    gl.bindVertexArray(vao);

    // the background needs mip-maps only when a pixel can be coarser than the finest texel:
    // level of detail log2(pixel / texel) - 0.5 > 0 somewhere, the smallest texel (2 / N)
    // 3^-0.75 sitting at a face's corners
    const pixel = 2 * Math.tan(s.fov * Math.PI / 360) / H;
    const mips = Math.log2(pixel / (2 / SCENE.env.size * Math.pow(3, -0.75))) - 0.5 > 0;
    let prog = P.background(mips);
    let u = prog.u;
    pass(prog, T.scene, W, H);
    sceneUniforms(u, s, W, H);
    gl.bindSampler(0, mips ? null : plainSampler);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindSampler(0, null);
    const rects = [sphereRect(s, s.mirror, W, H), sphereRect(s, s.matte, W, H)].filter(Boolean);
    if (rects.length) {
      prog = P.spheres(s);
      u = prog.u;
      gl.useProgram(prog.p);
      sceneUniforms(u, s, W, H);
      for (const r of rects) {
        gl.uniform4fv(u.uRect, r);
        gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
      }
    }
    mark('scene');


    const pyramid = s.bloom > 0 || s.op === 'retinex';
    if (pyramid) {
      const { K, sizes, A, B } = T;
      for (let k = 1; k <= K; k++) {
        const [w, h] = sizes[k];
        const src = k === 1 ? T.scene : A[k - 1];
        prog = P.down(k === 1);
        u = prog.u;
        pass(prog, A[k], w, h);
        bindTex(0, gl.TEXTURE_2D, src.tex);
        gl.uniform1i(u.uSrc, 0);
        gl.uniform2i(u.uSrcSize, sizes[k - 1][0], sizes[k - 1][1]);
        gl.uniform2f(u.uDstSize, w, h);
        gl.uniform1f(u.uThreshold, Math.pow(2, s.threshold));
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        prog = P.blur();
        u = prog.u;
        for (const [from, to, dir] of [[A[k], B[k], [1, 0]], [B[k], A[k], [0, 1]]]) {
          pass(prog, to, w, h);
          bindTex(0, gl.TEXTURE_2D, from.tex);
          gl.uniform1i(u.uSrc, 0);
          gl.uniform2i(u.uSrcSize, w, h);
          gl.uniform2i(u.uDir, dir[0], dir[1]);
          gl.drawArrays(gl.TRIANGLES, 0, 3);
        }
      }
      prog = P.combine();
      u = prog.u;
      const retinexW = retinexWeights(K, s.surrounds);
      for (let k = K; k >= 1; k--) {
        const [w, h] = sizes[k];
        pass(prog, B[k], w, h);
        bindTex(0, gl.TEXTURE_2D, A[k].tex);
        gl.uniform1i(u.uLevel, 0);
        // the coarsest level has no coarser one: bind any texture not being written
        bindTex(1, gl.TEXTURE_2D, k < K ? B[k + 1].tex : A[k].tex);
        gl.uniform1i(u.uCoarser, 1);
        const c = k < K ? sizes[k + 1] : sizes[k];
        gl.uniform2i(u.uCoarserSize, c[0], c[1]);
        gl.uniform2f(u.uDstSize, w, h);
        gl.uniform1i(u.uHasCoarser, k < K ? 1 : 0);
        gl.uniform1f(u.uBloomWeight, T.bloomW[k]);
        gl.uniform1f(u.uRetinexWeight, retinexW[k]);
        gl.drawArrays(gl.TRIANGLES, 0, 3);
      }
      mark('pyramid');
    }

    prog = P.final(s, pyramid);
    u = prog.u;
    pass(prog, null, W, H);
    bindTex(0, gl.TEXTURE_2D, T.scene.tex);
    gl.uniform1i(u.uScene, 0);
    bindTex(1, gl.TEXTURE_2D, T.B[1].tex);
    gl.uniform1i(u.uGlow, 1);
    gl.uniform2i(u.uGlowSize, T.sizes[1][0], T.sizes[1][1]);
    gl.uniform2f(u.uSize, W, H);
    gl.uniform1f(u.uBloom, s.bloom);
    gl.uniform1f(u.uSigma, s.sigma);
    gl.uniform1f(u.uN, s.n);
    gl.uniform1f(u.uGain, s.gain);
    gl.uniform1f(u.uOffset, s.offset);
    gl.uniform1f(u.uWhite, s.white);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    mark('final');
  }

  // ------------------------------------------------------------------ benchmark floor
  let floorTex = null;
  function drawFloor() {
    const W = canvas.width;
    const H = canvas.height;
    if (!floorTex || floorTex.w !== W || floorTex.h !== H) {
      if (floorTex) gl.deleteTexture(floorTex.tex);
      const px = new Uint8Array(W * H * 4);
      for (let i = 0; i < W * H; i++) {
        px[4 * i] = i % 251; px[4 * i + 1] = (i >> 3) % 253; px[4 * i + 2] = (i >> 7) % 255;
        px[4 * i + 3] = 255;
      }
      const tex = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D, tex);
      gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RGBA8, W, H);
      gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, px);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
      floorTex = { tex, w: W, h: H };
    }
    gl.bindVertexArray(vao);
    const prog = P.floor();
    pass(prog, null, W, H);
    bindTex(0, gl.TEXTURE_2D, floorTex.tex);
    gl.uniform1i(prog.u.uTex, 0);
    gl.uniform2f(prog.u.uSize, W, H);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  // ------------------------------------------------------------------ frame timing
  const samples = [];
  let timing = 'GPU timer';
  let query = null;
  function timedRender() {
    if (timerExt && !query) {
      query = gl.createQuery();
      gl.beginQuery(timerExt.TIME_ELAPSED_EXT, query);
      render();
      gl.endQuery(timerExt.TIME_ELAPSED_EXT);
    } else if (timerExt) {
      render();
    } else {
      timing = 'CPU, submit only';
      const t0 = performance.now();
      render();
      addSample(performance.now() - t0);
    }
  }
  let skipped = 0;
  function addSample(ms) {
    if (skipped < 2) { // the first frames compile programs and allocate targets
      skipped += 1;
      return;
    }
    samples.push(ms);
    if (samples.length > 30) samples.shift();
  }
  function pollTimer() {
    if (!query) return;
    if (!gl.getQueryParameter(query, gl.QUERY_RESULT_AVAILABLE)) return;
    const disjoint = gl.getParameter(timerExt.GPU_DISJOINT_EXT);
    if (!disjoint) addSample(gl.getQueryParameter(query, gl.QUERY_RESULT) / 1e6);
    gl.deleteQuery(query);
    query = null;
  }
  const frameMs = () => (samples.length ? samples.reduce((a, b) => a + b, 0) / samples.length : NaN);

  // ------------------------------------------------------------------ HUD and panel
  const signed = (v, d = 2) => (v >= 0 ? '+' : '') + v.toFixed(d);
  let hudAt = 0;
  function updateHud(force) {
    const now = performance.now();
    if (!force && now - hudAt < 250) return;
    hudAt = now;
    const s = state;
    const ms = frameMs();
    $('hud').textContent = [
      OP_NAMES[s.op] + ' (' + KEY_OF[s.op] + ')',
      'exposure ' + signed(s.ev) + ' EV',
      'bloom threshold ' + signed(s.threshold) + ' EV, strength ' + s.bloom.toFixed(2),
      'camera ' + s.pos.map((v) => v.toFixed(2)).join(', ') + '  yaw ' + s.yaw.toFixed(1)
        + '°  pitch ' + s.pitch.toFixed(1) + '°',
      'frame ' + (Number.isFinite(ms) ? ms.toFixed(2) + ' ms (' + timing + ', mean of '
        + samples.length + ')' : '…') + '  ' + canvas.width + '×' + canvas.height,
    ].join('\n');
  }

  const CONTROLS = [
    ['op', 'operator', 'select', OPS.map((o) => [o, OP_NAMES[o] + ' (' + KEY_OF[o] + ')'])],
    ['ev', 'exposure, EV (↑ ↓)', 'range', [DEFAULTS.ev - 12, DEFAULTS.ev + 12, EV_STEP]],
    ['threshold', 'bloom threshold, EV over white (← →)', 'range', [-4, 12, EV_STEP]],
    ['bloom', 'bloom strength', 'range', [0, 1, 0.01]],
    ['sigma', 'S-curve σ', 'number', [1e-4, 1e4, 0.05]],
    ['n', 'S-curve n', 'number', [0.05, 16, 0.1]],
    ['gain', 'retinex gain', 'number', [0, 100, 0.01]],
    ['offset', 'retinex offset', 'number', [-10, 10, 0.01]],
    ['surrounds', 'retinex surrounds: fine middle coarse', 'vec'],
    ['white', 'Reinhard white', 'number', [1e-3, 1e6, 0.1]],
    ['albedo', 'diffuse albedo', 'range', [0, 1, 0.01]],
    ['irradiance', 'diffuse light', 'select', [['cube', 'irradiance map'], ['sh9', 'SH9']]],
    ['fresnel', 'Fresnel on the mirror', 'checkbox'],
    ['f0', 'mirror F0', 'range', [0, 1, 0.01]],
    ['fov', 'field of view, °', 'range', [10, 120, 1]],
    ['pos', 'camera x y z', 'vec'],
    ['mirror', 'mirror sphere x y z r', 'vec'],
    ['matte', 'diffuse sphere x y z r', 'vec'],
  ];
  const inputs = {};

  function buildPanel() {
    const form = $('controls');
    for (const [key, label, kind, opts] of CONTROLS) {
      const row = document.createElement('label');
      row.className = 'row';
      const name = document.createElement('span');
      name.textContent = label;
      row.appendChild(name);
      let el;
      if (kind === 'select') {
        el = document.createElement('select');
        for (const [value, text] of opts) {
          const o = document.createElement('option');
          o.value = value;
          o.textContent = text;
          el.appendChild(o);
        }
      } else {
        el = document.createElement('input');
        el.type = kind === 'vec' ? 'text' : kind;
        if (kind === 'range' || kind === 'number') {
          [el.min, el.max, el.step] = opts.map(String);
        }
      }
      el.id = 'ctl-' + key;
      el.dataset.key = key;
      el.addEventListener(kind === 'checkbox' || kind === 'select' ? 'change' : 'input', () => {
        const v = kind === 'checkbox' ? el.checked : el.value;
        if (apply({ [key]: v }).length === 0) changed(key);
      });
      row.appendChild(el);
      if (kind === 'range') {
        const out = document.createElement('output');
        out.id = 'val-' + key;
        row.appendChild(out);
      }
      form.appendChild(row);
      inputs[key] = el;
    }
    $('reset-view').addEventListener('click', () => {
      apply({ pos: DEFAULTS.pos, yaw: DEFAULTS.yaw, pitch: DEFAULTS.pitch, fov: DEFAULTS.fov });
      changed();
    });
    $('reset-all').addEventListener('click', () => { state = clone(DEFAULTS); changed(); });
    $('copy-link').addEventListener('click', () => {
      writeHash();
      const done = () => { $('copy-link').textContent = 'link copied'; };
      const field = $('link');
      field.value = location.href;
      field.hidden = false;
      field.select();
      if (navigator.clipboard && navigator.clipboard.writeText) {
        navigator.clipboard.writeText(location.href).then(done, () => {});
      }
    });
  }

  // show the state in the panel; `skip` is the control being edited (left as typed)
  function syncPanel(skip) {
    for (const [key, el] of Object.entries(inputs)) {
      const v = state[key];
      const out = $('val-' + key);
      if (out) out.textContent = typeof v === 'number' ? fmt(v) : String(v);
      if (key === skip) continue;
      if (el.type === 'checkbox') el.checked = v;
      else if (Array.isArray(v)) el.value = v.map(fmt).join(', ');
      else el.value = typeof v === 'number' ? fmt(v) : v;
    }
  }

  let dirty = true;
  function changed(skip) {
    dirty = true;
    syncPanel(skip);
    scheduleHash();
    updateHud(true);
  }

  // ------------------------------------------------------------------ controls
  const held = new Set();
  function move(dt, keys) {
    const b = basis(state);
    const right = [b[0], b[1], b[2]];
    const back = [b[6], b[7], b[8]];
    let f = 0;
    let r = 0;
    for (const k of keys) {
      if (k === 'KeyW') f += 1;
      if (k === 'KeyS') f -= 1;
      if (k === 'KeyD') r += 1;
      if (k === 'KeyA') r -= 1;
    }
    const step = SPEED * dt * (shift ? 4 : 1);
    state.pos = state.pos.map((p, i) => p + step * (r * right[i] - f * back[i]));
  }

  function codeOf(e) {
    if (e.code && e.code !== 'Unidentified') return e.code;
    const k = (e.key || '').toUpperCase();
    return k.length === 1 ? 'Key' + k : e.key;
  }

  function typing(el) {
    return el && (el.tagName === 'INPUT' || el.tagName === 'SELECT' || el.tagName === 'TEXTAREA')
      && el.type !== 'range' && el.type !== 'checkbox';
  }

  let shift = false;
  window.addEventListener('keydown', (e) => {
    shift = e.shiftKey;
    if (e.ctrlKey || e.metaKey || e.altKey || typing(e.target)) return;
    const code = codeOf(e);
    let handled = true;
    if (MOVE_KEYS.has(code)) {
      if (!held.has(code)) move(1 / 30, [code]); // a tap moves too
      held.add(code);
    } else if (code === 'ArrowUp') state.ev = clean('ev', state.ev + EV_STEP);
    else if (code === 'ArrowDown') state.ev = clean('ev', state.ev - EV_STEP);
    else if (code === 'ArrowRight') state.threshold = clean('threshold', state.threshold + EV_STEP);
    else if (code === 'ArrowLeft') state.threshold = clean('threshold', state.threshold - EV_STEP);
    else if (code in OP_KEYS) state.op = OP_KEYS[code];
    else handled = false;
    if (handled) {
      e.preventDefault();
      changed();
    }
  });
  window.addEventListener('keyup', (e) => {
    shift = e.shiftKey;
    held.delete(codeOf(e));
  });
  window.addEventListener('blur', () => held.clear());

  let drag = null;
  canvas.addEventListener('pointerdown', (e) => {
    drag = { x: e.clientX, y: e.clientY };
    canvas.setPointerCapture(e.pointerId);
    canvas.focus();
  });
  canvas.addEventListener('pointermove', (e) => {
    if (!drag) return;
    const k = state.fov / Math.max(1, canvas.clientHeight); // the scene follows the pointer
    state.yaw += (e.clientX - drag.x) * k;
    state.pitch = clean('pitch', state.pitch + (e.clientY - drag.y) * k);
    drag = { x: e.clientX, y: e.clientY };
    changed();
  });
  const endDrag = (e) => {
    drag = null;
    if (canvas.hasPointerCapture(e.pointerId)) canvas.releasePointerCapture(e.pointerId);
  };
  canvas.addEventListener('pointerup', endDrag);
  canvas.addEventListener('pointercancel', endDrag);
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    state.fov = clean('fov', state.fov * Math.exp(e.deltaY * 0.001));
    changed();
  }, { passive: false });

  window.addEventListener('hashchange', () => {
    if (location.hash === lastHash) return;
    const rejected = apply(parseHash(location.hash).look);
    if (rejected.length) note('ignored link settings: ' + rejected.join(', '));
    changed();
  });

  canvas.addEventListener('webglcontextlost', (e) => {
    e.preventDefault();
    fatal('the GPU dropped this page\'s WebGL context; reload the page');
  });

  // ------------------------------------------------------------------ sizing and loop
  let fixedSize = null;
  function fit() {
    if (fixedSize) return;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) {
      canvas.width = w;
      canvas.height = h;
      dirty = true;
    }
  }
  function setSize(w, h) {
    fixedSize = [w, h];
    canvas.width = w;
    canvas.height = h;
    const dpr = window.devicePixelRatio || 1;
    canvas.style.width = w / dpr + 'px';
    canvas.style.height = h / dpr + 'px';
    dirty = true;
  }
  window.addEventListener('resize', () => { fit(); });

  let last = performance.now();
  function frame(now) {
    const dt = Math.min(0.1, Math.max(0, (now - last) / 1000));
    last = now;
    fit();
    if (held.size) {
      move(dt, held);
      changed();
    }
    if (dirty) {
      dirty = false;
      timedRender();
    }
    pollTimer();
    updateHud(false);
    requestAnimationFrame(frame);
  }

  // ------------------------------------------------------------------ test and bench hook
  function toBase64(px) {
    let s = '';
    const chunk = 0x8000;
    for (let i = 0; i < px.length; i += chunk) {
      s += String.fromCharCode.apply(null, px.subarray(i, i + chunk));
    }
    return btoa(s);
  }

  function readFrame() {
    render();
    const W = canvas.width;
    const H = canvas.height;
    const px = new Uint8Array(W * H * 4);
    gl.readPixels(0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const flipped = new Uint8Array(px.length); // row 0 at the top, as images are stored
    const row = W * 4;
    for (let y = 0; y < H; y++) flipped.set(px.subarray((H - 1 - y) * row, (H - y) * row), y * row);
    dirty = true; // the canvas shows the frame again on the next animation frame
    return { width: W, height: H, data: toBase64(flipped) };
  }

  // the cheapest view of an environment: one cube-map read per pixel, straight to the
  // canvas (no float target, no spheres, no tone curve): the bound under the viewer
  function drawCube() {
    const W = canvas.width;
    const H = canvas.height;
    gl.bindVertexArray(vao);
    const prog = P.background(false);
    pass(prog, null, W, H);
    sceneUniforms(prog.u, state, W, H);
    gl.bindSampler(0, plainSampler);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindSampler(0, null);
  }

  // mean wall time of n frames, each waited for (a 1-pixel read-back); modes: 'viewer'
  // (the frame as shown), 'floor' (one full-screen textured quad), 'cube' (drawCube)
  function bench(n, mode) {
    const px = new Uint8Array(4);
    const one = { floor: drawFloor, cube: drawCube, viewer: render }[mode];
    if (!one) throw new Error('bench mode must be viewer, floor or cube, not ' + mode);
    const step = () => {
      one();
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px); // wait for the frame
    };
    for (let i = 0; i < Math.min(3, n); i++) step(); // warm-up: programs, targets, caches
    const t0 = performance.now();
    for (let i = 0; i < n; i++) step();
    const mean = (performance.now() - t0) / n;
    const result = {
      mode, frames: n, width: canvas.width, height: canvas.height, mean_ms: mean,
      op: state.op, bloom: state.bloom, renderer: hook.info.renderer,
    };
    hook.benchResult = result;
    console.log('hdrig bench: ' + JSON.stringify(result));
    $('bench').textContent = 'benchmark (' + mode + '): mean ' + mean.toFixed(3) + ' ms over '
      + n + ' frames at ' + canvas.width + '×' + canvas.height;
    $('bench').hidden = false;
    dirty = true;
    return result;
  }

  Object.assign(hook, {
    state: () => clone(state),
    defaults: () => clone(DEFAULTS),
    set(partial) {
      const rejected = apply(partial);
      if (rejected.length) throw new Error('rejected settings: ' + rejected.join(', '));
      changed();
      render();
      return clone(state);
    },
    setSize,
    render,
    read: readFrame,
    frameMs,
    bench,
    hash: () => toHash(state),
    profile(n) {
      const acc = {};
      for (let i = 0; i < n; i++) {
        PROFILE = [];
        render();
        const px = new Uint8Array(4);
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
        for (let j = 1; j < PROFILE.length; j++) {
          acc[PROFILE[j][0]] = (acc[PROFILE[j][0]] || 0) + (PROFILE[j][1] - PROFILE[j - 1][1]) / n;
        }
        PROFILE = null;
      }
      return acc;
    },
  });

  // ------------------------------------------------------------------ start
  buildPanel();
  const start = parseHash(location.hash);
  const rejected = apply(start.look);
  if (rejected.length) note('ignored link settings: ' + rejected.join(', '));
  showNotes();
  if (start.page.size) {
    const m = /^(\d+)x(\d+)$/.exec(start.page.size);
    if (m) setSize(Number(m[1]), Number(m[2]));
  }
  fit();
  syncPanel();
  try {
    render();
  } catch (err) {
    fatal('rendering failed: ' + err.message);
    return;
  }
  updateHud(true);
  hook.ready = true;
  requestAnimationFrame(frame);
  if (start.page.bench) {
    const n = Math.max(1, Number(start.page.bench) || 100);
    setTimeout(() => bench(n, start.page.floor ? 'floor' : 'viewer'), 0);
  }
})();
