# The documentation site: docs/*.md as they are, README.md as its front page (docs/hooks.py), and
# an API reference read from the docstrings (mkdocstrings, docs/api/).  Built in CI with
# `mkdocs build --strict`: a broken link between pages, a page missing from the nav or an API
# entry naming a function that no longer exists fails the build.  No external inventories (CI
# has no network).
site_name: suitcase_jax
site_description: JAX-vectorised basins of attraction of the towed two-wheeled (rocking) suitcase
docs_dir: docs
site_dir: site
use_directory_urls: false
theme:
  name: mkdocs
hooks:
  - docs/hooks.py
exclude_docs: |
  hooks.py
validation:
  omitted_files: warn       # a docs/*.md page not in the nav below is an error under --strict
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md                      # README.md (docs/hooks.py)
  - Model: model.md
  - Numerics: numerics.md
  - "The paper's claims": paper_claims.md
  - Sweeps and results files: sweeps.md
  - Scaling out: scaling.md
  - Plotting: plotting.md
  - Basins beyond the grid: basins.md
  - Fractions and edge tracking: basins_edge.md
  - Engine: engine.md
  - Performance: performance.md
  - Performance log: performance-log.md
  - API reference:
      - api/index.md
      - Package and runtime: api/package.md
      - Model: api/model.md
      - Simulation and batches: api/engine.md
      - Basins: api/basins.md
      - Plotting: api/plot.md
      - Command line: api/cli.md

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null     # the docstrings are prose (Markdown/backticks), no sections
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2
