site_name: FIL Cloud
site_description: Federated imitation learning for cloud robotics
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  font: false  # no web fonts fetched: the site reads offline
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  not_found: warn
  anchors: warn
hooks:
  - scripts/mkdocs_hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            members_order: source
            docstring_style: google
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Architecture: architecture.md
  - The parts:
      - The world: world.md
      - The learning core: learning-core.md
      - Fusion rules and screening: fusion.md
      - The cloud server: cloud-server.md
      - The robot client: robot-client.md
  - Deployment and operations: deployment.md
  - Reference:
      - Command lines: reference/cli.md
      - REST API: reference/api.md
      - Configuration: reference/configuration.md
      - Robot client (Python): reference/robot-client-api.md
  - Experiments:
      - Overview: experiments/index.md
      - The test bed: experiments/testbed.md
      - The full runs: experiments/full-runs.md
      - The paper's configuration, 8 seeds: experiments/paper-run.md
      - Imitation study: experiments/imitation.md
      - Weather check: experiments/weather.md
      - What a guide lacks: experiments/guides.md
      - Fusion that knows what each robot has seen: experiments/ood.md
      - Which teacher knows which scene: experiments/teachers.md
      - Faulty and poisoned robots: experiments/robustness.md
  - Benchmarks: benchmarks.md
  - Status: status.md
  - Dependencies: dependencies.md
