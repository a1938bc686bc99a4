site_name: quadpend
site_description: A MuJoCo physics-in-the-loop testbed for model-predictive control of an inverted pendulum on a quadrotor
repo_url: https://github.com/quadpend/quadpend
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  font: false          # no web fonts: the site builds and reads offline
  features: [navigation.sections, navigation.top, content.code.copy, search.suggest]
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [build/docs-src]   # the package laid out as installed (docs/hooks.py builds it): the
          options:                  # repository's own quadpend/ folder holds only the top of the package
            show_root_heading: true
            show_source: false
            docstring_style: google
            members_order: source
            heading_level: 2
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:          # --8<-- "examples/x.py" includes a file of the repository
      base_path: ["."]
      check_paths: true
not_in_nav: |
  /report/report.md
  /edges.md
  /envelope.md
exclude_docs: |
  hooks.py
  data/
nav:
  - Home: index.md
  - Tutorials:
      - A first run and its recording: tutorials/first-run.md
      - Your first scenario: tutorials/first-scenario.md
      - Your own controller: tutorials/own-controller.md
      - A sweep, as a DataFrame: tutorials/sweep-dataframe.md
      - Gymnasium and a policy of your own: tutorials/gymnasium-policy.md
      - A robustness scorecard of your controller: tutorials/robustness-scorecard.md
  - How-to guides:
      - Wind, faults and turbulence: how-to/wind-faults-turbulence.md
      - Latency and motor lag: how-to/latency-motor-lag.md
      - Circular flight: how-to/circular-flight.md
      - Sweeps on an existing Dask cluster: how-to/dask-cluster.md
      - The headless viewer and screenshots: how-to/headless-viewer.md
      - expect gates in CI: how-to/expect-gates-ci.md
      - Score a controller with quadpend bench: how-to/bench.md
      - The Python API in a notebook: how-to/notebook-api.md
  - Reference:
      - Command line: reference/cli.md
      - Scenario files: reference/scenario.md
      - Disturbances and faults: reference/disturbances-faults.md
      - Controllers: reference/controllers.md
      - Sweep specs: reference/sweep.md
      - Robustness specs: reference/robustness.md
      - Bench suites: reference/bench.md
      - Metrics: reference/metrics.md
      - Recordings: reference/recording.md
      - Python API: reference/python-api.md
      - Limits and hostile input: reference/limits.md
  - Explanation:
      - Physics and conventions: explanation/physics.md
      - Where the paper and the physics differ: explanation/paper-vs-physics.md
      - The paper's claims: explanation/claims.md
      - The operating envelope: explanation/envelope.md
      - The nonlinear MPC: explanation/nmpc.md
      - Benchmarks: explanation/benchmarks.md
      - The vector env and batched runs: explanation/vector-env.md
      - The bench suite and its scorecard: explanation/bench.md
      - Security and limits: explanation/security.md
      - 'The lockstep bridge: protocol': explanation/bridge-protocol.md
      - Architecture: explanation/architecture.md
  - Contributing: contributing.md
