# ghost deployments: `make serve` (server + worker), then `make deploy` (or `prefect deploy --all`
# with PREFECT_API_URL set). Values in {{ $VAR }} come from the environment at deploy time:
#   GHOST_REPO   checkout the process worker runs flows from (make deploy: this folder)
#   GHOST_STORE  store URI          GHOST_INBOX  inbox folder or fsspec glob
#   GHOST_TRAIN_POOL  pool for train/evaluate: ghost-process locally, ghost-gpu in compose
# Credentials never go here: the server reads PREFECT_SERVER_API_AUTH_STRING, clients and
# workers PREFECT_API_AUTH_STRING, S3 clients AWS_* from their own environment.
# Settings are not re-typed here: a deployment labels (and trains) with the flows' defaults, the
# ones `ghost label` and `ghost train` use, so both give the same label version. Only places are
# set here (store, inbox, run and report folders); tests/flows/test_deployments.py fails on a key
# the flow does not take and on any setting with a default, repeated or changed.
name: ghost
prefect-version: 3.9.1

build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $GHOST_REPO }}"

definitions:
  work_pool: &process_pool
    name: ghost-process
    work_queue_name: default
    job_variables:
      env:
        PREFECT_SERVER_ANALYTICS_ENABLED: "false"
  train_pool: &train_pool
    name: "{{ $GHOST_TRAIN_POOL }}"
    work_queue_name: default

deployments:
  - name: dataset
    description: Label a list of videos and/or an inbox into the store (one task per SfM work unit).
    entrypoint: flows/dataset.py:dataset
    tags: [ghost, labeling]
    work_pool: *process_pool
    parameters:
      store: "{{ $GHOST_STORE }}"
      inputs: []
      inbox: "{{ $GHOST_INBOX }}"

  - name: relabel-nightly
    description: Label inbox videos the store lacks at the current label version; nightly.
    entrypoint: flows/relabel.py:relabel
    tags: [ghost, labeling, scheduled]
    work_pool: *process_pool
    schedules:
      - cron: "0 2 * * *"
        timezone: UTC
        active: true
    concurrency_limit: 1  # a slow night must not overlap the next one
    parameters:
      inbox: "{{ $GHOST_INBOX }}"
      store: "{{ $GHOST_STORE }}"

  - name: train
    description: Train the path-proposal model on the store's latest complete label version.
    entrypoint: flows/train.py:train
    tags: [ghost, training]
    work_pool: *train_pool
    parameters:
      config:
        store: "{{ $GHOST_STORE }}"
        run_dir: ./data/runs/train

  - name: evaluate
    description: Soft IoU on OpenLaneV2 subset B for a checkpoint.
    entrypoint: flows/evaluate.py:evaluate
    tags: [ghost, evaluation]
    work_pool: *train_pool
    parameters:
      config:
        openlanev2_root: ./data/openlanev2
        checkpoint: ./data/runs/train/best.pt
        report_dir: ./data/runs/evaluate
