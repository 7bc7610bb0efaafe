# The study: sample → train → eval → export → report, for every robot × family.
# Every cmd is an `ikpipe` command (ikpipe/cli.py → ikpipe/stages/<stage>.py); deps name
# every module and robot file the stage loads and no other (the model families as one package:
# the registry in ikpipe/models/__init__.py imports them all; the evaluation package's
# __init__ imports all its modules too; export modules one by one, the DLS export loads
# only its own), and params the keys it reads, so changing one family's parameters reruns
# only that family's stages. tests/test_architecture.py checks the deps against the imports.
# The robots are the keys of params.yaml's `sample` (one list): `foreach: ${sample}` and
# `matrix: robot: ${sample}` (a matrix over a mapping iterates over its keys) both expand them.
stages:
  # A robot declared by its URDF in params.yaml's `urdf_robots` (its key the study's robot name):
  # the chain written as the robot file every later stage of that robot reads (ikpipe/robots/<key>.yaml,
  # a DVC output, so editing the URDF or its base/tip reruns the robot's stages).
  robot:
    foreach: ${urdf_robots}
    do:
      cmd: >-
        ikpipe robot ${item.urdf} --base ${item.base} --tip ${item.tip} --task ${item.task}
        --length-unit ${item.length_unit} --name ${key} --out ikpipe/robots/${key}.yaml
      deps:
        - ${item.urdf}
        - ikpipe/__init__.py
        - ikpipe/cli.py
        - ikpipe/commandline.py
        - ikpipe/interrupts.py
        - ikpipe/errors.py
        - ikpipe/fileio
        - ikpipe/kinematics
        - ikpipe/urdf.py
        - ikpipe/yamlio.py
        - ikpipe/stages/__init__.py
        - ikpipe/stages/inputs.py
      outs:
        - ikpipe/robots/${key}.yaml

  sample:
    foreach: ${sample}
    do:
      cmd: >-
        ikpipe sample ${key} --params params.yaml --out data/${key}/dataset.h5
      deps:
        - ikpipe/robots/${key}.yaml
        - ikpipe/robots/wam7.yaml   # the teleop master whose workspace declares titan2's region
        - ikpipe/__init__.py
        - ikpipe/cli.py
        - ikpipe/commandline.py
        - ikpipe/interrupts.py
        - ikpipe/resources.py
        - ikpipe/errors.py
        - ikpipe/fileio
        - ikpipe/params.py
        - ikpipe/settings.py
        - ikpipe/kinematics
        - ikpipe/urdf.py
        - ikpipe/yamlio.py
        - ikpipe/region.py
        - ikpipe/dataset.py
        - ikpipe/sampling.py
        - ikpipe/taskspace.py
        - ikpipe/teleop.py
        - ikpipe/stages/__init__.py
        - ikpipe/stages/inputs.py
        - ikpipe/stages/sample.py
      params:
        - sample.${key}
      outs:
        - data/${key}/dataset.h5

  train:
    matrix:
      robot: ${sample}   # the robots: the keys of `sample` (one entry per robot)
      family: ${families}
    cmd: >-
      ikpipe train ${item.robot} ${item.family} --data data/${item.robot}/dataset.h5
      --out data/${item.robot}/${item.family} --params params.yaml
    deps:
      - data/${item.robot}/dataset.h5
      - ikpipe/robots/${item.robot}.yaml
      - ikpipe/__init__.py
      - ikpipe/cli.py
      - ikpipe/commandline.py
      - ikpipe/interrupts.py
      - ikpipe/resources.py
      - ikpipe/errors.py
      - ikpipe/fileio
      - ikpipe/params.py
      - ikpipe/settings.py
      - ikpipe/kinematics
      - ikpipe/urdf.py
      - ikpipe/yamlio.py
      - ikpipe/region.py
      - ikpipe/dataset.py
      - ikpipe/sampling.py
      - ikpipe/taskspace.py
      - ikpipe/teleop.py
      - ikpipe/stages/__init__.py
      - ikpipe/stages/inputs.py
      - ikpipe/stages/train.py
      - ikpipe/mlflow_runs/__init__.py
      - ikpipe/mlflow_runs/experiments.py
      - ikpipe/mlflow_runs/logged_models.py
      - ikpipe/mlflow_runs/registry.py
      - ikpipe/mlflow_runs/runs.py
      - ikpipe/mlflow_runs/store.py
      - ikpipe/mlflow_runs/summaries.py
      - ikpipe/mlflow_runs/sweeps.py
      - ikpipe/mlflow_runs/ui.py
      - ikpipe/models
      - ikpipe/fitting.py
    params:
      - train.${item.family}
    outs:
      - data/${item.robot}/${item.family}/model
      # the run id eval and export resume: beside the model (a new run never changes the
      # model's hash) and not cached (every run has its own)
      - data/${item.robot}/${item.family}/mlflow_run.json:
          cache: false
    metrics:
      - data/${item.robot}/${item.family}/train_metrics.json:
          cache: false

  eval:
    matrix:
      robot: ${sample}   # the robots: the keys of `sample` (one entry per robot)
      family: ${families}
    cmd: >-
      ikpipe eval ${item.robot} ${item.family} --model data/${item.robot}/${item.family}/model
      --data data/${item.robot}/dataset.h5 --out data/${item.robot}/${item.family}/eval --params params.yaml
      --reference data/${item.robot}/dls/eval/reference.h5
    deps:
      - data/${item.robot}/${item.family}/model
      - data/${item.robot}/dataset.h5
      - data/${item.robot}/dls/eval/reference.h5
      - ikpipe/robots/${item.robot}.yaml
      - ikpipe/robots/wam7.yaml   # the teleop master of the eval trajectories (titan2's)
      - ikpipe/__init__.py
      - ikpipe/cli.py
      - ikpipe/commandline.py
      - ikpipe/interrupts.py
      - ikpipe/resources.py
      - ikpipe/errors.py
      - ikpipe/fileio
      - ikpipe/params.py
      - ikpipe/settings.py
      - ikpipe/kinematics
      - ikpipe/urdf.py
      - ikpipe/yamlio.py
      - ikpipe/region.py
      - ikpipe/dataset.py
      - ikpipe/sampling.py
      - ikpipe/taskspace.py
      - ikpipe/teleop.py
      - ikpipe/stages/__init__.py
      - ikpipe/stages/inputs.py
      - ikpipe/stages/evaluate.py
      - ikpipe/mlflow_runs/__init__.py
      - ikpipe/mlflow_runs/experiments.py
      - ikpipe/mlflow_runs/logged_models.py
      - ikpipe/mlflow_runs/registry.py
      - ikpipe/mlflow_runs/runs.py
      - ikpipe/mlflow_runs/store.py
      - ikpipe/mlflow_runs/summaries.py
      - ikpipe/mlflow_runs/sweeps.py
      - ikpipe/mlflow_runs/ui.py
      - ikpipe/models
      - ikpipe/evaluation
    params:
      - eval
    outs:
      - data/${item.robot}/${item.family}/eval/plots
      - data/${item.robot}/${item.family}/eval/eval.json:
          cache: false
      - data/${item.robot}/${item.family}/eval/timing.json:
          cache: false
    metrics:
      - data/${item.robot}/${item.family}/eval/metrics.json:
          cache: false
    plots:
      - data/${item.robot}/${item.family}/eval/curves:
          cache: false
          x: t

  eval-dls:
    foreach: ${sample}
    do:
      cmd: >-
        ikpipe eval-dls ${key} --data data/${key}/dataset.h5 --out data/${key}/dls/eval --params params.yaml
      deps:
        - data/${key}/dataset.h5
        - ikpipe/robots/${key}.yaml
        - ikpipe/robots/wam7.yaml   # the teleop master of the eval trajectories (titan2's)
        - ikpipe/__init__.py
        - ikpipe/cli.py
        - ikpipe/commandline.py
        - ikpipe/interrupts.py
        - ikpipe/resources.py
        - ikpipe/errors.py
        - ikpipe/fileio
        - ikpipe/params.py
        - ikpipe/settings.py
        - ikpipe/kinematics
        - ikpipe/urdf.py
        - ikpipe/yamlio.py
        - ikpipe/region.py
        - ikpipe/dataset.py
        - ikpipe/sampling.py
        - ikpipe/taskspace.py
        - ikpipe/teleop.py
        - ikpipe/stages/__init__.py
        - ikpipe/stages/inputs.py
        - ikpipe/stages/evaluate.py
        - ikpipe/stages/reference.py
        - ikpipe/mlflow_runs/__init__.py
        - ikpipe/mlflow_runs/experiments.py
        - ikpipe/mlflow_runs/logged_models.py
        - ikpipe/mlflow_runs/registry.py
        - ikpipe/mlflow_runs/runs.py
        - ikpipe/mlflow_runs/store.py
        - ikpipe/mlflow_runs/summaries.py
        - ikpipe/mlflow_runs/sweeps.py
        - ikpipe/mlflow_runs/ui.py
        - ikpipe/evaluation
      params:
        - eval
      outs:
        - data/${key}/dls/eval/plots
        - data/${key}/dls/eval/reference.h5
        - data/${key}/dls/eval/eval.json:
            cache: false
        - data/${key}/dls/eval/timing.json:
            cache: false
      metrics:
        - data/${key}/dls/eval/metrics.json:
            cache: false
      plots:
        - data/${key}/dls/eval/curves:
            cache: false
            x: t

  export:
    matrix:
      robot: ${sample}   # the robots: the keys of `sample` (one entry per robot)
      family: ${families}
    cmd: >-
      ikpipe export ${item.robot} ${item.family} --model data/${item.robot}/${item.family}/model
      --params params.yaml --out data/${item.robot}/${item.family}/export
    deps:
      - data/${item.robot}/${item.family}/model
      - ikpipe/robots/${item.robot}.yaml
      - ikpipe/__init__.py
      - ikpipe/cli.py
      - ikpipe/commandline.py
      - ikpipe/interrupts.py
      - ikpipe/errors.py
      - ikpipe/fileio
      - ikpipe/resources.py
      - ikpipe/params.py
      - ikpipe/settings.py
      - ikpipe/kinematics
      - ikpipe/urdf.py
      - ikpipe/yamlio.py
      - ikpipe/region.py
      - ikpipe/sampling.py
      - ikpipe/taskspace.py
      - ikpipe/teleop.py
      - ikpipe/stages/__init__.py
      - ikpipe/stages/inputs.py
      - ikpipe/stages/export.py
      - ikpipe/mlflow_runs/__init__.py
      - ikpipe/mlflow_runs/experiments.py
      - ikpipe/mlflow_runs/logged_models.py
      - ikpipe/mlflow_runs/registry.py
      - ikpipe/mlflow_runs/runs.py
      - ikpipe/mlflow_runs/store.py
      - ikpipe/mlflow_runs/summaries.py
      - ikpipe/mlflow_runs/sweeps.py
      - ikpipe/mlflow_runs/ui.py
      - ikpipe/models
      - ikpipe/export/__init__.py
      - ikpipe/export/verify.py
      - ikpipe/export/cbuild.py
      - ikpipe/export/text.py
      - ikpipe/export/c.py
      - ikpipe/export/kernels_c.py
      - ikpipe/export/fuzzy_c.py
      - ikpipe/export/dls_c.py
      - ikpipe/export/onnx.py
    params:
      - export.${item.family}
    outs:
      - data/${item.robot}/${item.family}/export

  export-dls:
    foreach: ${sample}
    do:
      cmd: ikpipe export-dls ${key} --params params.yaml --out data/${key}/dls/export
      deps:
        - ikpipe/robots/${key}.yaml
        - ikpipe/__init__.py
        - ikpipe/cli.py
        - ikpipe/commandline.py
        - ikpipe/interrupts.py
        - ikpipe/errors.py
        - ikpipe/fileio
        - ikpipe/params.py
        - ikpipe/settings.py
        - ikpipe/kinematics
        - ikpipe/urdf.py
        - ikpipe/yamlio.py
        - ikpipe/region.py
        - ikpipe/sampling.py
        - ikpipe/taskspace.py
        - ikpipe/teleop.py
        - ikpipe/stages/__init__.py
        - ikpipe/stages/inputs.py
        - ikpipe/stages/export.py
        - ikpipe/mlflow_runs/__init__.py
        - ikpipe/mlflow_runs/experiments.py
        - ikpipe/mlflow_runs/logged_models.py
        - ikpipe/mlflow_runs/registry.py
        - ikpipe/mlflow_runs/runs.py
        - ikpipe/mlflow_runs/store.py
        - ikpipe/mlflow_runs/summaries.py
        - ikpipe/mlflow_runs/sweeps.py
        - ikpipe/mlflow_runs/ui.py
        - ikpipe/export/__init__.py
        - ikpipe/export/verify.py
        - ikpipe/export/cbuild.py
        - ikpipe/export/dls_c.py
      params:
        - sample.${key}.damping
      outs:
        - data/${key}/dls/export

  sim:
    matrix:
      robot: ${sample}   # the robots: the keys of `sample` (one entry per robot)
      family: ${sim.families}
    cmd: >-
      ikpipe sim ${item.robot} ${item.family} --model data/${item.robot}/${item.family}/export/c
      --params params.yaml --out data/${item.robot}/${item.family}/sim
    deps:
      - data/${item.robot}/${item.family}/export
      - ikpipe/robots/${item.robot}.yaml
      - ikpipe/robots/wam7.yaml   # the teleop master of the eval trajectories (titan2's)
      - ikpipe/__init__.py
      - ikpipe/cli.py
      - ikpipe/commandline.py
      - ikpipe/interrupts.py
      - ikpipe/errors.py
      - ikpipe/fileio
      - ikpipe/resources.py
      - ikpipe/params.py
      - ikpipe/settings.py
      - ikpipe/kinematics
      - ikpipe/urdf.py
      - ikpipe/yamlio.py
      - ikpipe/region.py
      - ikpipe/sampling.py
      - ikpipe/taskspace.py
      - ikpipe/teleop.py
      - ikpipe/stages/__init__.py
      - ikpipe/stages/sim.py
      - ikpipe/evaluation
      - ikpipe/export/__init__.py
      - ikpipe/export/verify.py
      - ikpipe/export/cbuild.py
      - ikpipe/export/dls_c.py
      - ikpipe/sim
    params:
      - sim
      - eval.trajectories
      - sample
    outs:
      - data/${item.robot}/${item.family}/sim/sim.json:
          cache: false
      - data/${item.robot}/${item.family}/sim/timing.json:
          cache: false
    plots:
      - data/${item.robot}/${item.family}/sim/curves:
          cache: false
          x: t

  report:
    cmd: >-
      ikpipe report --data-root data --thesis-setup runs/thesis --stage-log runs/study/repro.log
      --out reports --docs docs/results --mlflow
    deps:
      - data
      - runs/thesis   # the evaluations of a params/thesis.yaml run, committed (docs/discussion.md: the thesis at its own setup)
      - runs/study/repro.log   # the timestamped log of the default study's last full dvc repro, committed
      - ikpipe/__init__.py
      - ikpipe/cli.py
      - ikpipe/commandline.py
      - ikpipe/interrupts.py
      - ikpipe/mlflow_runs/__init__.py
      - ikpipe/mlflow_runs/experiments.py
      - ikpipe/mlflow_runs/logged_models.py
      - ikpipe/mlflow_runs/registry.py
      - ikpipe/mlflow_runs/runs.py
      - ikpipe/mlflow_runs/store.py
      - ikpipe/mlflow_runs/summaries.py
      - ikpipe/mlflow_runs/sweeps.py
      - ikpipe/mlflow_runs/ui.py
      - ikpipe/resources.py
      - ikpipe/errors.py
      - ikpipe/fileio
      - ikpipe/kinematics
      - ikpipe/urdf.py
      - ikpipe/yamlio.py
      - ikpipe/region.py
      - ikpipe/taskspace.py
      - ikpipe/teleop.py
      - ikpipe/stages/__init__.py
      - ikpipe/stages/inputs.py
      - ikpipe/stages/report.py
      - ikpipe/stages/report_sim.py
      - ikpipe/stages/report_thesis.py
      - ikpipe/stages/report_times.py
      - ikpipe/evaluation
      - ikpipe/settings.py
    outs:
      - reports
      - docs/results:   # the docs site's results page, committed with the dvc.lock it comes from
          cache: false
