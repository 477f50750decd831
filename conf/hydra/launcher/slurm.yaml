# SLURM cluster (hydra-submitit-launcher, the `cluster` extra: pip install -e ".[cluster]"):
# `train.py --multirun` run on a login node submits one
# SLURM job per sweep point (a job array) and waits for them; each job runs train.py's task on
# its node, writes its job folder in the shared sweep folder, and the sweep callback keeps
# table.md / table.tex there current as jobs finish. submitit's logs: <sweep dir>/.submitit/.
#   python train.py --multirun sweep=fusion experiment=transcg data.root=/data/transcg seed=1,2,3 \
#       hydra/launcher=slurm hydra.launcher.partition=gpu
# Multi-GPU training per sweep point (Lightning DDP, one process per GPU, started by SLURM's srun;
# Lightning reads the ranks from SLURM's environment):
#       hydra/launcher=slurm hydra.launcher.gpus_per_node=4 hydra.launcher.tasks_per_node=4 \
#       trainer=ddp trainer.devices=4
# (several nodes: hydra.launcher.nodes=N with trainer.num_nodes=N). Do NOT use trainer=ddp in a
# local multirun (basic / joblib launcher): Lightning's DDP re-launches sys.argv for each rank,
# which is the whole sweep. The plugin's own config is `hydra/launcher=submitit_slurm`.
defaults:
  - submitit_slurm

partition: null         # SLURM partition (sbatch -p), e.g. gpu; null = the cluster's default
account: null           # sbatch --account, where the cluster bills by account
qos: null               # sbatch --qos
constraint: null        # sbatch --constraint, e.g. a100|h100
timeout_min: 480        # wall-clock limit per job: one 40-epoch TransCG run is ~5 h on an RTX 4090-class GPU (README, "Reproducing the paper")
nodes: 1
gpus_per_node: 1
tasks_per_node: 1       # processes per node: equal to gpus_per_node for DDP
cpus_per_task: 8        # CPU cores per process, for data loading (data.num_workers up to this)
mem_gb: 64              # host memory per node
array_parallelism: 16   # at most this many sweep points run at the same time
max_num_timeout: 0      # resubmissions after a timeout; >0 needs ckpt_path=... resuming (see README)
setup: null             # shell lines before the job starts, e.g. ["source .venv/bin/activate"]
