// Times one ONNX model on ONNX Runtime's CPU execution provider, for bench/compare_torch.py.
//
//   node bench/time_onnxruntime.js ONNXRUNTIME_NODE_DIR SPEC.json
//
// SPEC.json: {"model": path, "threads": n, "runs": n, "output": name, "output_file": path,
//             "inputs": [{"name", "dims", "file"}], optionally "profile_prefix": path and
//             "profile_runs": n}, each input file raw little-endian float32.
// Prints one JSON line: {"session_s", "runs_s": [...], "provider": "cpu", "version", "profile"};
// writes the last run's output as raw float32 to output_file. The first run is the cold one.
// With profile_prefix, profile_runs more runs go through ORT's profiler and "profile" names
// the Chrome-trace JSON it wrote.
'use strict';
const fs = require('fs');
const path = require('path');

async function main() {
  if (process.argv.length !== 4) {
    console.error('usage: node time_onnxruntime.js ONNXRUNTIME_NODE_DIR SPEC.json');
    process.exit(2);
  }
  const ort = require(path.resolve(process.argv[2]));
  const spec = JSON.parse(fs.readFileSync(process.argv[3], 'utf8'));
  const feeds = {};
  for (const input of spec.inputs) {
    const bytes = fs.readFileSync(input.file);
    const data = new Float32Array(bytes.buffer, bytes.byteOffset, bytes.byteLength / 4);
    const count = input.dims.reduce((a, b) => a * b, 1);
    if (data.length !== count) throw new Error(`${input.file}: ${data.length} floats, ${input.name} needs ${count}`);
    feeds[input.name] = new ort.Tensor('float32', data, input.dims);
  }
  const t0 = process.hrtime.bigint();
  const session = await ort.InferenceSession.create(spec.model, {
    executionProviders: ['cpu'],
    intraOpNumThreads: spec.threads,
    interOpNumThreads: 1,
    graphOptimizationLevel: 'all',
  });
  const session_s = Number(process.hrtime.bigint() - t0) * 1e-9;
  const runs_s = [];
  let out = null;
  for (let i = 0; i < spec.runs; ++i) {
    const t = process.hrtime.bigint();
    const result = await session.run(feeds);
    runs_s.push(Number(process.hrtime.bigint() - t) * 1e-9);
    out = result[spec.output];
  }
  fs.writeFileSync(spec.output_file, Buffer.from(out.data.buffer, out.data.byteOffset, out.data.byteLength));
  const version = require(path.join(path.resolve(process.argv[2]), 'package.json')).version;
  // Per-node times come from a second session with ORT's profiler on, so that the
  // profiler's own cost never enters runs_s; its file holds every run's node events.
  let profile = null;
  if (spec.profile_prefix) {
    const profiled = await ort.InferenceSession.create(spec.model, {
      executionProviders: ['cpu'],
      intraOpNumThreads: spec.threads,
      interOpNumThreads: 1,
      graphOptimizationLevel: 'all',
      enableProfiling: true,
      profileFilePrefix: spec.profile_prefix,
    });
    for (let i = 0; i < spec.profile_runs; ++i) await profiled.run(feeds);
    profiled.endProfiling();
    const dir = path.dirname(spec.profile_prefix);
    const base = path.basename(spec.profile_prefix);
    const files = fs.readdirSync(dir).filter((f) => f.startsWith(base) && f.endsWith('.json'));
    if (files.length !== 1) throw new Error(`ONNX Runtime's profile: ${files.length} files ${spec.profile_prefix}*.json`);
    profile = path.join(dir, files[0]);
  }
  console.log(JSON.stringify({session_s, runs_s, provider: 'cpu', version, dims: out.dims, profile}));
}

main().catch((e) => {
  console.error('time_onnxruntime: ' + (e && e.message ? e.message : e));
  process.exit(1);
});
