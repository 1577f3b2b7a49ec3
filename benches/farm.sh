#!/usr/bin/env bash
# The farm on one machine: one Cornell box job (256×256, SPP samples per
# pixel) rendered by 1, 2 and 4 `radiant worker` processes (one render
# thread each) behind `radiant serve --database … --no-render`.
#
#   cargo build --release && benches/farm.sh [SPP] [BATCH_S]
#
# First the same job rendered by one process (`radiant render --threads
# 1`), for its samples/s. Then for each worker count the job's samples/s
# (camera paths per second of wall time, from the job's own progress) and
# where the workers' and the server's time went (the workers' summary
# lines on SIGTERM, the server's "farm job ends" log line):
#   render_s  rendering batches;
#   claim_s   claiming them (the render threads wait for it);
#   write_s   writing them back (overlapped with rendering the next one);
#   wait_s    the part of write_s the next batch waited for;
#   merge_s   the server taking done batches and adding them up;
#   ckpt_s    the server writing the merged film to `results`;
#   publish_s the server making frames and progress from it.
# overhead = (claim + write + merge + ckpt) / render: every second spent
# moving batches, whoever waits for it. stall = (claim + wait) / render:
# what the workers' render threads waited for.
#
# PostgreSQL: RADIANT_BENCH_DATABASE_URL, or a throwaway cluster started by
# .ci/postgres (and stopped at the end).
set -euo pipefail
cd "$(dirname "$0")/.."
SPP="${1:-128}"
BATCH_S="${2:-2}"
BIN="${RADIANT_BIN:-target/release/radiant}"
[ -x "$BIN" ] || { echo "build first: cargo build --release"; exit 1; }
WORK="$(mktemp -d "${TMPDIR:-/tmp}/radiant-farm-bench.XXXXXX")"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  [ -n "${PG_DIR:-}" ] && "$PG_DIR/stop" >/dev/null 2>&1 || true
}
trap cleanup EXIT

URL="${RADIANT_BENCH_DATABASE_URL:-}"
if [ -z "$URL" ]; then
  URL="$(.ci/postgres 2>"$WORK/pg.log")"
  PG_DIR="$(sed -n 's/^PostgreSQL cluster in //p' "$WORK/pg.log")"
fi

ONE="$("$BIN" render cornell-box --spp "$SPP" --seed 1 --threads 1 --stats -o "$WORK/one.exr" \
  | python3 -c 'import json,sys; print(round(json.load(sys.stdin)["samples_per_s"]))')"
echo "one process, 1 thread: $ONE samples/s"
echo "workers,spp,seconds,samples_per_s,batches,render_s,claim_s,write_s,wait_s,merge_s,ckpt_s,publish_s,overhead,stall"
for N in 1 2 4; do
  DB="bench_${N}_$$"
  psql -q "$URL" -c "DROP DATABASE IF EXISTS $DB" -c "CREATE DATABASE $DB" >/dev/null 2>&1
  DURL="${URL%/*}/$DB"
  RUST_LOG=radiant=info "$BIN" serve --addr 127.0.0.1:0 --data-dir "$WORK/data-$N" \
    --database "$DURL" --no-render >"$WORK/serve-$N.out" 2>"$WORK/serve-$N.err" &
  pids+=($!)
  spid=$!
  for _ in $(seq 200); do grep -q "listening on" "$WORK/serve-$N.out" && break; sleep 0.05; done
  BASE="$(sed -n 's/^radiant: listening on //p' "$WORK/serve-$N.out")"
  wpids=()
  for i in $(seq "$N"); do
    RUST_LOG=radiant=warn "$BIN" worker --database "$DURL" --threads 1 --batch-s "$BATCH_S" \
      --name "w$i" >"$WORK/worker-$N-$i.out" 2>"$WORK/worker-$N-$i.err" &
    pids+=($!)
    wpids+=($!)
  done
  sleep 1
  ID="$(curl -sf -XPOST "$BASE/v1/jobs" -H 'content-type: application/json' \
    -d "{\"scene\":\"cornell-box\",\"settings\":{\"spp\":$SPP,\"seed\":1}}" \
    | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')"
  while :; do
    J="$(curl -sf "$BASE/v1/jobs/$ID")"
    S="$(echo "$J" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')"
    [ "$S" = completed ] && break
    [ "$S" = failed ] || [ "$S" = canceled ] && { echo "job $S: $J"; exit 1; }
    sleep 0.2
  done
  for p in "${wpids[@]}"; do kill -TERM "$p"; wait "$p" 2>/dev/null || true; done
  kill -TERM "$spid"; wait "$spid" 2>/dev/null || true
  python3 - "$WORK" "$N" "$SPP" "$J" <<'EOF'
import glob, json, re, sys
work, n, spp, job = sys.argv[1], sys.argv[2], int(sys.argv[3]), json.loads(sys.argv[4])
tot = {"batches": 0, "render_s": 0.0, "claim_s": 0.0, "write_s": 0.0, "wait_s": 0.0}
for f in glob.glob(f"{work}/worker-{n}-*.out"):
    for line in open(f):
        if "stopped:" in line:
            for k, v in re.findall(r"(\w+)=([\d.]+)", line):
                if k in tot:
                    tot[k] += float(v)
srv = {"merge_s": 0.0, "checkpoint_s": 0.0, "publish_s": 0.0}
for line in open(f"{work}/serve-{n}.err"):
    if "farm job ends" in line:
        for k, v in re.findall(r"(\w+)=([\d.]+)", line):
            if k in srv:
                srv[k] = float(v)
p = job["progress"]
seconds = p["elapsed_s"]
render = max(tot["render_s"], 1e-9)
over = (tot["claim_s"] + tot["write_s"] + srv["merge_s"] + srv["checkpoint_s"]) / render
stall = (tot["claim_s"] + tot["wait_s"]) / render
print(f'{n},{spp},{seconds:.2f},{p["paths"] / seconds:.0f},{int(tot["batches"])},'
      f'{tot["render_s"]:.2f},{tot["claim_s"]:.3f},{tot["write_s"]:.3f},{tot["wait_s"]:.3f},'
      f'{srv["merge_s"]:.3f},{srv["checkpoint_s"]:.3f},{srv["publish_s"]:.3f},'
      f'{100 * over:.2f}%,{100 * stall:.2f}%')
EOF
done
