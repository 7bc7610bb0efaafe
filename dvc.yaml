# The study: sample → train → eval → export → report, for every robot × family.
# Every cmd is an `ikpipe` command; deps name the modules each stage imports. Loading
# ikpipe.models imports every family, so model stages depend on the whole package.
stages:
  sample:
    foreach: ${sample}
    do:
      cmd: >-
        ikpipe sample ${key} --n ${item.n} --seed ${item.seed} --damping ${item.damping}
        --sampler ${item.sampler} --split ${item.split} --params params.yaml --out data/${key}/dataset.h5
      deps:
        - ikpipe/robots/${key}.yaml
        - ikpipe/kinematics.py
        - ikpipe/region.py
        - ikpipe/dataset.py
      params:
        - sample.${key}
      outs:
        - data/${key}/dataset.h5

  train:
    matrix:
      robot: ${robots}
      family: ${families}
    cmd: >-
      ikpipe train ${item.robot} ${item.family} --data data/${item.robot}/dataset.h5
      --out data/${item.robot}/${item.family} --params params.yaml
    deps:
      - data/${item.robot}/dataset.h5
      - ikpipe/models
      - ikpipe/region.py
      - ikpipe/tracking.py
    params:
      - train.${item.family}
    outs:
      - data/${item.robot}/${item.family}/model
    metrics:
      - data/${item.robot}/${item.family}/train_metrics.json:
          cache: false

  eval:
    matrix:
      robot: ${robots}
      family: ${families}
    cmd: >-
      ikpipe eval ${item.robot} ${item.family} --model data/${item.robot}/${item.family}/model
      --data data/${item.robot}/dataset.h5 --out data/${item.robot}/${item.family}/eval --params params.yaml
    deps:
      - data/${item.robot}/${item.family}/model
      - data/${item.robot}/dataset.h5
      - ikpipe/evaluation
      - ikpipe/dataset.py
      - ikpipe/models
      - ikpipe/region.py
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
        ikpipe eval ${key} dls --data data/${key}/dataset.h5 --out data/${key}/dls/eval --params params.yaml
      deps:
        - data/${key}/dataset.h5
        - ikpipe/evaluation
        - ikpipe/dataset.py
        - ikpipe/region.py
        - ikpipe/kinematics.py
      params:
        - eval
      outs:
        - data/${key}/dls/eval/plots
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
      robot: ${robots}
      family: ${families}
    cmd: >-
      ikpipe export ${item.robot} ${item.family} --model data/${item.robot}/${item.family}/model
      --params params.yaml --out data/${item.robot}/${item.family}/export
    deps:
      - data/${item.robot}/${item.family}/model
      - ikpipe/export
      - ikpipe/models
      - ikpipe/region.py
    params:
      - export.${item.family}
    outs:
      - data/${item.robot}/${item.family}/export

  export-dls:
    foreach: ${sample}
    do:
      cmd: ikpipe export ${key} dls --format c --damping ${item.damping} --out data/${key}/dls/export
      deps:
        - ikpipe/export
        - ikpipe/kinematics.py
        - ikpipe/robots/${key}.yaml
      params:
        - sample.${key}.damping
      outs:
        - data/${key}/dls/export

  report:
    cmd: ikpipe report --data-root data --out reports
    deps:
      - data
      - ikpipe/report.py
    outs:
      - reports
