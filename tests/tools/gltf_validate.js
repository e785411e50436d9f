// Validate glTF/GLB files with the Khronos glTF-Validator (npm: gltf-validator) and print one
// JSON object per file: {file, errors, warnings, infos, hints, messages: [[severity, code, pointer]]}.
// Usage: node gltf_validate.js FILE... (NODE_PATH or a local node_modules must hold gltf-validator)
const validator = require('gltf-validator');
const fs = require('fs');
(async () => {
  for (const f of process.argv.slice(2)) {
    const r = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)));
    const i = r.issues;
    console.log(JSON.stringify({file: f, errors: i.numErrors, warnings: i.numWarnings, infos: i.numInfos,
      hints: i.numHints, messages: i.messages.map(m => [m.severity, m.code, m.pointer])}));
  }
})().catch(e => { console.error(String(e)); process.exit(1); });
