# The documentation site: `mkdocs build --strict` (run by .ci/run) renders docs/ with
# mkdocs-material and the API reference from the docstrings with mkdocstrings; a broken link,
# a missing page or a docstring griffe cannot read fails the build.
site_name: emcsim
site_description: A discrete-event simulator of edge-assisted model predictive control (E-MPC)
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - How-to:
      - Write a scenario: howto-scenarios.md
      - Sweeps, exports and plots: howto-sweeps.md
      - Capacity planning: howto-plan.md
      - Your own world: howto-own-world.md
      - A real place: howto-real-place.md
  - Reference:
      - Command line: cli.md
      - Result columns: results-columns.md
      - Python API: api.md
      - Model: model.md
      - Glossary: glossary.md
  - Background:
      - Design notes: design.md
      - Calibration: calibration.md
      - Reproduction: reproduction.md
      - "Results: the map-160 plan": results/plan_map160.md
      - "Results: the same, seeds from 100000": results/plan_map160_seed100000.md
      - "Results: the map-160 plan, late work kept": results/plan_map160_keep.md
      - "Results: kept, seeds from 100000": results/plan_map160_keep_seed100000.md
      - "Results: the fleet plan": results/fleet_plan.md
      - "Results: the Helsinki plan": results/helsinki_plan.md
