// The self-contained viewer (file://): for known surface points (glTF frame, with the face
// normal), put the camera in front of the point, project it with the viewer's camera, move the
// mouse there and read the temperature readout. Then exercise the palette and range controls.
// args: { url, points: [{p: [x,y,z], n: [x,y,z]}], distance, shots: {default, whiteHot} }
export default async function (page, args) {
  await page.goto(args.url);
  await page.waitForFunction(() => window.thermal3d && (window.thermal3d.ready || window.thermal3d.error),
                             null, { timeout: 120000 });
  const error = await page.evaluate(() => window.thermal3d.error);
  if (error) return { error };
  const initial = await page.evaluate(() => ({
    palette: window.thermal3d.palette, range: window.thermal3d.range,
    legendText: document.getElementById("t3d-legend").width > 0,
  }));
  await page.screenshot({ path: args.shots.default });
  const probes = [];
  for (const pt of args.points) {
    const at = await page.evaluate(({ p, n, d }) => {
      const t = window.thermal3d, { THREE } = t;
      const P = new THREE.Vector3(...p), N = new THREE.Vector3(...n).normalize();
      t.camera.position.copy(P).addScaledVector(N, d);
      t.controls.target.copy(P);
      t.controls.update();
      t.render();
      return t.project(...p);
    }, { p: pt.p, n: pt.n, d: args.distance });
    await page.mouse.move(at.clientX, at.clientY);
    const read = await page.evaluate(() => {
      const el = document.getElementById("t3d-readout");
      return { text: el.textContent, value: el.dataset.temperature, row: el.dataset.row,
               col: el.dataset.col, probe: window.thermal3d.lastProbe };
    });
    probes.push({ at, ...read });
  }
  // controls: palette and range through the page's own inputs
  await page.evaluate(() => window.thermal3d.fitCamera());
  await page.selectOption("#t3d-palette", "white-hot");
  await page.fill("#t3d-min", "10");
  await page.fill("#t3d-max", "20");
  await page.dispatchEvent("#t3d-max", "change");
  const after = await page.evaluate(() => ({ palette: window.thermal3d.palette, range: window.thermal3d.range }));
  await page.screenshot({ path: args.shots.whiteHot });
  return { initial, probes, after };
}
