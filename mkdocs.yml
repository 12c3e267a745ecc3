site_name: hydracollab
site_description: Adaptive collaborative perception as a multi-agent reinforcement learning environment
docs_dir: docs
site_dir: site
strict: true  # a broken link, anchor or API reference fails the build (CI runs mkdocs build --strict)
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
exclude_docs: |
  *.pt
  *.json
  /results/**/frames/
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  links:
    not_found: warn
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Environment spec: spec.md
  - Model and presets: model.md
  - Policies: policies.md
  - Channel and links: channel.md
  - Crowded roads: crowded.md
  - Errors that persist (v2): persistent_errors.md
  - Training a gate: training.md
  - RL libraries: rl_libraries.md
  - Make your own: make_your_own.md
  - Experiments: experiments.md
  - Results: results.md
  - Design notes: design_notes.md
  - API reference: api.md
  - Changelog: changelog.md
