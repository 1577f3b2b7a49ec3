// Runs the Khronos glTF validator (npm: gltf-validator) on each file named
// on the command line and prints one line per file: errors, warnings,
// infos, hints and the codes of the issues. Exits 1 if any file has errors
// that are not expected for it (see EXPECTED below).
//
//   npm install gltf-validator
//   NODE_PATH=node_modules node tests/data/gltf/validate.js tests/data/gltf/*.gl* scenes/models/*.glb
const fs = require('fs');
const path = require('path');
const validator = require('gltf-validator');

// Files made invalid on purpose, and the error codes they are meant to have.
const EXPECTED = {
  'escape.gltf': ['IO_ERROR'],
};

async function main() {
  let bad = 0;
  for (const file of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
      uri: path.basename(file),
      externalResourceFunction: (uri) =>
        new Promise((resolve, reject) => {
          const p = path.resolve(path.dirname(file), decodeURIComponent(uri));
          fs.readFile(p, (err, data) => (err ? reject(err.toString()) : resolve(new Uint8Array(data))));
        }),
    });
    const i = report.issues;
    const codes = [...new Set(i.messages.map((m) => `${['E', 'W', 'I', 'H'][m.severity]}:${m.code}`))];
    const errors = i.messages.filter((m) => m.severity === 0).map((m) => m.code);
    const allowed = EXPECTED[path.basename(file)] || [];
    const unexpected = errors.filter((c) => !allowed.includes(c));
    if (unexpected.length) bad++;
    console.log(
      `${path.basename(file)}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ${i.numHints} hints` +
        (codes.length ? ` [${codes.join(', ')}]` : '') +
        (unexpected.length ? '  UNEXPECTED' : ''),
    );
  }
  process.exit(bad ? 1 : 0);
}
main();
