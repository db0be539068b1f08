#!/bin/bash
# alt4.sh N OUT name=path=ENV...
n=$1; out=$2; shift 2
cd /work/main
for i in $(seq $n); do
  for spec in "$@"; do
    IFS='|' read name path envs <<< "$spec"
    r=$(env $envs PYTHONPATH=$path .venv/bin/python bench/results/round6/mix.py)
    echo "$name $r" >> $out
  done
  set -- "${@:2}" "$1"
done
