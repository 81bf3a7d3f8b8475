# Wall time of the engines on this machine: the same 10 runs (the paper's example 1, both methods, held-out
# seeds 1..5, the shipped settings) through the local pool and through a local Dask cluster.
#   time rig bench bench/timing.yaml --out /tmp/timing-local --workers 2
#   dask scheduler --host 127.0.0.1 --port 8786 &  dask worker tcp://127.0.0.1:8786 --nworkers 2 --nthreads 1 &
#   time rig bench bench/timing.yaml --out /tmp/timing-dask --scheduler tcp://127.0.0.1:8786
scenarios: [../scenarios/table1-8x8-empty.yaml]
methods: [simplified, improved]
seeds: 1..5
