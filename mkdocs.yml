# The documentation site: .venv/bin/mkdocs serve (or build --strict, as .ci/run does); the `docs` extra installs
# MkDocs, mkdocs-material and mkdocstrings. docs/scenario-reference.md is generated: python -m controllers.reference
site_name: hybrid_transport
site_description: DeReCo, object-adaptive decentralized multi-robot cooperative transport, in MuJoCo
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
nav:
  - Home: index.md
  - Architecture: architecture.md
  - The object-adaptive task: object-adaptive-task.md
  - The safety filter: safety-filter.md
  - Sim-to-real: sim-to-real.md
  - Training: training.md
  - Benchmarks: benchmarks.md
  - Results:
      - results/index.md
      - Table I: results/table1.md
      - Seed-0 ablations: results/ablations.md
      - The procedural training family: results/procedural.md
      - Sim-to-real: results/sim-to-real.md
  - Commands: commands.md
  - Scenario-file reference: scenario-reference.md
  - API reference: api.md
