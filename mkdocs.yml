site_name: r2i-agent
site_description: "R2I (Recall to Imagine): DreamerV3 with a state-space-model world model, behind a Stable-Baselines3 face."
docs_dir: docs
theme:
  name: readthedocs
  navigation_depth: 3

# `mkdocs build --strict` (run by .ci/run) turns every warning below into an error.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: info  # a page missing from the nav is still built and its links checked
    not_found: warn
    absolute_links: warn

# tools/mkdocs_hooks.py adds each study's benchmarks/results/<study>/README.md and plots as
# the pages under "Benchmarks", and fills `<!-- readme:NAME -->` with README.md's NAME block.
hooks:
  - tools/mkdocs_hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            extensions:
              - tools/griffe_extensions.py:SphinxRoles
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments: environments.md
  - Presets and their cost: presets.md
  - Model files: model-format.md
  - Scaling out: scaling.md
  - rl_zoo3, videos and TensorBoard: ecosystem.md
  - R2I and the paper: paper.md
  - Architecture: architecture.md
  - Benchmarks:  # tools/mkdocs_hooks.py adds every study's page after this one
      - benchmarks.md
  - API reference: api.md
  - Development: development.md
