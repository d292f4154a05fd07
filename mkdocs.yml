# The documentation site: mkdocs build --strict (tests/test_docs.py builds it so, warnings are
# errors). The how-to pages are docs/*.md (the source; they read on GitHub as well); the CLI
# reference (the argparse parser), the API reference (the docstrings) and the architecture
# page (the README's section) are generated at build time by docs/hooks.py: one source each.
site_name: mcl — Monte Carlo localization for 2D lidars
site_description: Fast numba MCL with mirror preprocessing and sim-vs-real diagnosis
docs_dir: docs
site_dir: site
use_directory_urls: false
strict: true
exclude_docs: |
  /hooks.py
hooks:
  - docs/hooks.py
theme:
  name: material
  font: false  # system fonts: the site loads nothing from other hosts
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: indigo
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            heading_level: 2
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Using it:
      - Command line: command-line.md
      - "Watching a run: run.mcap, run.rrd": watching.md
      - Configuration: configuration.md
      - Library: library.md
      - Recordings and maps: recordings.md
      - Reports: reports.md
  - How it works:
      - Is it lost?: health.md
      - Mirrors: mirrors.md
      - Sim-vs-real diagnosis: diagnosis.md
      - Against your simulator: diagnose-against-simulator.md
      - "Fleet scale: mcl batch": batch.md
      - ROS 2 node: node.md
      - Architecture: architecture.md
  - Measured:
      - Performance: performance.md
      - Accuracy: accuracy.md
  - CLI reference: cli.md
  - API reference: api/index.md  # its pages are added by docs/hooks.py
