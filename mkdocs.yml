# The documentation site: `make docs` (site/, opened from disk: site/index.html). Offline: no
# web fonts, no remote script, mathematics converted to MathML at build time
# (scripts/mkdocs_hooks.py). No search: Material's search runs in a web worker, which a page
# opened from disk may not start, and its offline plugin loads a shim from unpkg.com.
site_name: bayes_gpdm
site_description: Bayesian Gaussian-process dynamical models of human motion with contact
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false  # links name the .html files, so the pages open from disk

theme:
  name: material
  font: false  # system fonts: nothing fetched from Google Fonts
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

plugins:
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false  # executed beforehand, with a cache: scripts/execute_notebooks.py
      include_requirejs: false
      cache_dir: !ENV [BAYES_GPDM_DOCS_CACHE, build/docs/mkdocs-jupyter-cache]
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - scripts/griffe_rst.py:RstToMarkdown
            docstring_style: google
            docstring_options:
              ignore_init_summary: true
              warn_missing_types: false  # the signatures carry the types
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_source: false
            show_submodules: false
            show_signature_annotations: false
            line_length: 100

extra:
  generator: false  # no "Made with Material for MkDocs" link off the site

hooks:
  - scripts/mkdocs_hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

nav:
  - Getting started: index.md
  - Notation: notation.md
  - The model:
      - Model and uncertainty: model.md
      - The three levels of the predictive: predictive-levels.md
  - Guides:
      - Your own BVH or ASF/AMC: guides/own-data.md
      - Hand labels and your own states: guides/hand-labels.md
      - Reading a report: guides/reading-a-report.md
      - Running a study: guides/running-a-study.md
      - Inputs tried, and what each gets: inputs.md
  - Notebooks:
      - notebooks/index.md
      - notebooks/01_walk_switching.ipynb
      - notebooks/02_hyperparameter_posterior.ipynb
      - notebooks/03_latent_trajectory_posterior.ipynb
      - notebooks/04_your_own_data.ipynb
  - API reference:
      - api/index.md
      - api/base.md
      - api/motion.md
      - api/kinematics.md
      - api/features.md
      - api/contacts.md
      - api/latent.md
      - api/optim.md
      - api/dynamics.md
      - api/switching.md
      - api/inference.md
      - api/predictive.md
      - api/metrics.md
      - api/experiment.md
      - api/report.md
      - api/bench.md
      - api/study.md
      - api/cli.md
