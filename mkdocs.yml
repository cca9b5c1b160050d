site_name: jadsumo
site_description: SUMO co-simulation of jam-absorption driving with data assimilation
edit_uri: ""
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Scenarios:
      - Writing scenarios: scenarios.md
      - Scenario reference: scenario-reference.md
  - The run directory: run-directory.md
  - The models: models.md
  - Plug-ins: plugins.md
  - Experiments: experiments.md
  - Python API: api.md
  - Command line: cli.md
  - Architecture: ARCHITECTURE.md
  - Results: RESULTS.md

hooks:
  - tools/mkdocs_hooks.py

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 3
            merge_init_into_class: true
            separate_signature: true
