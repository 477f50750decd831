# Where runs write: outputs/<task>/<date_time>/ (multirun: outputs/<task>/multirun/<date_time>/<job>/).
# A new folder per run, so nothing written before is overwritten.
run:
  dir: outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
# sweep.resume=<a sweep folder> (train.yaml) runs the sweep in that folder again.
sweep:
  dir: ${htmnet.sweep_dir:'outputs/${task_name}/multirun/${now:%Y-%m-%d_%H-%M-%S}'}
  subdir: ${hydra.job.num}
job:
  chdir: false
job_logging:
  formatters:
    simple:
      format: "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"
