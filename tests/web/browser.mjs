// Runs one browser task in headless Debian Chromium through playwright-core:
//   node browser.mjs TASK.mjs [JSON_ARGS]
// TASK.mjs exports `default async function (page, args, context)` returning JSON-able data,
// printed on stdout as one JSON line prefixed with "RESULT ". Page errors and console errors
// are collected and returned too (as `pageErrors`). Chromium: $THERMAL3D_CHROMIUM or
// /usr/bin/chromium, software WebGL (SwiftShader), a fresh profile, no network services.
import { chromium } from "playwright-core";
import { mkdtemp, rm } from "node:fs/promises";
import { tmpdir } from "node:os";
import path from "node:path";
import { pathToFileURL } from "node:url";

const [taskFile, argText] = process.argv.slice(2);
const args = argText ? JSON.parse(argText) : {};
const task = (await import(pathToFileURL(path.resolve(taskFile)).href)).default;
const profile = await mkdtemp(path.join(tmpdir(), "thermal3d-chromium-"));
const context = await chromium.launchPersistentContext(profile, {
  executablePath: process.env.THERMAL3D_CHROMIUM || "/usr/bin/chromium",
  headless: true,
  viewport: { width: args.width || 800, height: args.height || 600 },
  deviceScaleFactor: 1,
  args: [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--use-angle=swiftshader", "--use-gl=angle", "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist", "--allow-file-access-from-files",
  ],
});
const pageErrors = [];
let code = 0;
try {
  const page = context.pages()[0] || (await context.newPage());
  page.on("pageerror", (e) => pageErrors.push(String(e)));
  page.on("console", (m) => { if (m.type() === "error") pageErrors.push("console: " + m.text()); });
  const result = await task(page, args, context);
  process.stdout.write("RESULT " + JSON.stringify({ result, pageErrors }) + "\n");
} catch (e) {
  process.stderr.write(String(e && e.stack ? e.stack : e) + "\n" + pageErrors.join("\n") + "\n");
  code = 1;
} finally {
  await context.close();
  await rm(profile, { recursive: true, force: true });
}
process.exit(code);
