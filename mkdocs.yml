site_name: rljax
site_description: Reinforcement learning as pure JAX functions, each run one XLA program
docs_dir: docs
exclude_docs: |
  hooks.py
# --strict fails on every one of these: a broken link or anchor, a page missing from the nav
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          # read the source statically (griffe): building the docs does not import jax
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]

nav:
  - Home: index.md
  - Architecture: architecture.md
  - Environments: environments.md
  - Brax environments: brax.md
  - Running normalisation: normalization.md
  - Algorithms:
      - PPO: algorithms/ppo.md
      - REINFORCE: algorithms/reinforce.md
      - DQN: algorithms/dqn.md
      - PQN: algorithms/pqn.md
      - SAC: algorithms/sac.md
      - TD3: algorithms/td3.md
      - Tabular Q-learning: algorithms/q_learning.md
  - Presets and robustness:
      - Presets and robustness: presets.md
      - Where the presets come from: preset_sources.md
  - The lecture's experiment: lecture.md
  - Command line and cache: cli.md
  - Sweeps and devices: sweeps.md
  - Performance: performance.md
  - Development: development.md
  - Mutation testing: mutation_testing.md
  - API reference:
      - Environments: api/envs.md
      - Core: api/core.md
      - Algorithms: api/algos.md
      - Runtime: api/runtime.md
      - Tools: api/tools.md
