# The documentation site: mkdocs build --strict (tests/test_docs.py builds it so, warnings are
# errors). The how-to pages are the README's sections and the CLI reference is the argparse
# parser, both generated at build time by docs/hooks.py: one source each, nothing to drift.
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
  - How-to: howto/index.md
  - CLI reference: cli.md
  - Reports: reports.md
  - API reference: api/index.md
