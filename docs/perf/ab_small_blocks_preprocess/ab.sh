#!/bin/bash
# A/B: base (b7df0ed) vs new, alternating, whole batches, forced k=0,6, then per-op
export XDG_RUNTIME_DIR=/tmp
cd /work/scratch/ab1
for i in 1 2 3 4; do
  for v in base new; do
    if [ $v = base ]; then B=/work/scratch/base/target/release/gated-ssd; D=/work/scratch/base; else B=/work/main/target/release/gated-ssd; D=/work/main; fi
    (cd $D && $B bench --forced --cases 0,6 --runs 10 --no-peak --json /work/scratch/ab1/$v.$i.json --out /work/scratch/ab1/out_$v > /dev/null 2>&1)
  done
done
for i in 1 2; do
  for v in base new; do
    if [ $v = base ]; then B=/work/scratch/base/target/release/gated-ssd; D=/work/scratch/base; else B=/work/main/target/release/gated-ssd; D=/work/main; fi
    (cd $D && $B bench --forced --cases 6 --runs 2 --per-op --no-peak --out /work/scratch/ab1/po_$v > /work/scratch/ab1/perop_$v.$i.txt 2>&1)
  done
done
python3 - <<'P'
import json,glob,statistics
for v in ("base","new"):
    meds=[]
    for f in sorted(glob.glob(f"/work/scratch/ab1/{v}.*.json")):
        j=json.load(open(f))
        meds.append([round(c['default']['gpu_ms']['median'],1) for c in j['cases']])
    print(v, meds, "median of all:", statistics.median([m for x in meds for m in x]))
P
