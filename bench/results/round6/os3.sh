#!/bin/bash
n=$1; out=$2; shift 2
cd /work/main
ARGS="--tetrahedra --field density --azimuth -50 --elevation 35 --zoom 1.1 --range 0.9:3.0 --opacity 0:0,0.06:0,0.12:0.05,0.4:0.15,1:0.6 --colormap turbo --repetitions 144"
for i in $(seq $n); do
  for spec in "$@"; do
    name=${spec%%=*}; path=${spec#*=}
    s=$(date +%s.%N)
    PYTHONPATH=$path .venv/bin/python -c "import sys; from pbvr.cli import main; sys.exit(main())" render $ARGS --stats ${TMPDIR:-/tmp}/pbvr-os3.json -o ${TMPDIR:-/tmp}/pbvr-os3.png --force -q 2>/dev/null
    e=$(date +%s.%N)
    python3 -c "import json;s=json.load(open('${TMPDIR:-/tmp}/pbvr-os3.json'));print('$name', round($e-$s,3), round(s['sampling_seconds'],3), round(s['render_seconds'],4))" >> $out
  done
  set -- "${@:2}" "$1"
done
