// three.js's GLTFLoader on a Thermal 3D GLB in headless Chromium: load, render with the
// file's own materials (KHR_materials_unlit -> MeshBasicMaterial), screenshot, and decode the
// temperature data texture the way docs/gltf.md tells a three.js client to (bufferView ->
// createImageBitmap without colour conversion -> canvas -> codes -> °C).
// args: { bundle, glb, shot, probes: [[row, col], ...], width, height, background: [r,g,b] }
import { readFile } from "node:fs/promises";

export default async function (page, args) {
  await page.goto("about:blank");
  await page.setViewportSize({ width: args.width, height: args.height });
  await page.addScriptTag({ path: args.bundle });
  const glb = (await readFile(args.glb)).toString("base64");
  const out = await page.evaluate(async ({ glb, probes, width, height, background }) => {
    const { THREE, GLTFLoader } = window.THERMAL3D_THREE;
    const bin = atob(glb), bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const gltf = await new Promise((ok, bad) => new GLTFLoader().parse(bytes.buffer, "", ok, bad));
    document.body.style.margin = "0";
    const renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
    renderer.setPixelRatio(1);
    renderer.setSize(width, height);
    renderer.setClearColor(new THREE.Color().setRGB(...background.map((c) => c / 255), THREE.SRGBColorSpace), 1);
    document.body.appendChild(renderer.domElement);
    const scene = new THREE.Scene();
    scene.add(gltf.scene);
    const box = new THREE.Box3().setFromObject(gltf.scene);
    const centre = box.getCenter(new THREE.Vector3());
    const radius = box.getSize(new THREE.Vector3()).length() / 2;
    const camera = new THREE.PerspectiveCamera(40, width / height, radius / 100, radius * 20);
    camera.position.copy(centre).addScaledVector(new THREE.Vector3(1, 0.7, 1.3).normalize(), radius * 3);
    camera.lookAt(centre);
    renderer.render(scene, camera);

    const materials = [];
    gltf.scene.traverse((o) => { if (o.isMesh) materials.push(o.material); });
    const mat = materials[0];
    // the metadata, as a three.js client finds it
    const meta = gltf.asset.extras.thermal3d;
    const info = meta.temperature;
    const json = gltf.parser.json;
    const dataTex = await gltf.parser.getDependency("texture", mat.userData.thermal3d.temperatureTexture);
    const buf = await gltf.parser.getDependency("bufferView", json.images[info.image].bufferView);
    const bmp = await createImageBitmap(new Blob([buf], { type: "image/png" }),
                                        { premultiplyAlpha: "none", colorSpaceConversion: "none" });
    const canvas = new OffscreenCanvas(bmp.width, bmp.height);
    const ctx = canvas.getContext("2d", { willReadFrequently: true });
    ctx.drawImage(bmp, 0, 0);
    const px = ctx.getImageData(0, 0, bmp.width, bmp.height).data;
    const decode = (row, col) => {
      const i = (row * bmp.width + col) * 4;
      const q = (px[i] << 16) | (px[i + 1] << 8) | px[i + 2];
      return q === info.noData ? null : info.offset + info.scale * q;
    };
    let noData = 0;
    for (let i = 0; i < bmp.width * bmp.height; i++) {
      if (((px[i * 4] << 16) | (px[i * 4 + 1] << 8) | px[i * 4 + 2]) === info.noData) noData++;
    }
    return {
      materialType: mat.type, hasMap: !!mat.map, mapColorSpace: mat.map && mat.map.colorSpace,
      dataMagNearest: dataTex.magFilter === THREE.NearestFilter,
      dataMinNearest: dataTex.minFilter === THREE.NearestFilter,
      width: bmp.width, height: bmp.height, noData,
      probes: probes.map(([r, c]) => decode(r, c)),
      meshes: materials.length, palette: meta.display.palette,
    };
  }, { glb, probes: args.probes, width: args.width, height: args.height, background: args.background });
  await page.screenshot({ path: args.shot, clip: { x: 0, y: 0, width: args.width, height: args.height } });
  return out;
}
