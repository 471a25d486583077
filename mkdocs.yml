# The documentation site: `pip install -e '.[docs]' && mkdocs build --strict` (.ci/run does it).
# Nothing is fetched at build or view time: no web fonts (font: false), no plugin that downloads.
site_name: manipcal
site_description: >-
  Calibrate serial arms and wheeled bases from measured data: find what the nominal model gets
  wrong, name the cause, measure the gain.
docs_dir: docs
site_dir: site
strict: true
# the hook's own source is no page of the site
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/generate.py
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

nav:
  - Getting started: index.md
  - Tutorials:
      - An arm from a tracker file: tutorials/arm.md
      - Several markers, planes and sockets: tutorials/measurements.md
      - Planning the poses: tutorials/planning.md
      - Compensation: tutorials/compensation.md
      - Wheeled bases: tutorials/bases.md
      - The mobile manipulator: mobile_manipulator.md
      - Fleets: fleet.md
  - How the diagnosis decides: diagnosis.md
  - Reference:
      - Tracker CSV: reference/tracker-csv.md
      - Measurement CSV: reference/measurement-csv.md
      - OptiOdom session layout: reference/optiodom.md
      - Base spec TOML: reference/base-spec.md
      - calibration.json: reference/calibration-json.md
      - report.json and the output folder: reference/report-json.md
      - Command line: reference/cli.md
      - Python API: reference/api.md
      - Architecture: architecture.md
  - Benchmarks:
      - Figures and how to reproduce them: benchmarks.md
      - The benchmarks in full: benchmarks-full.md
  - Studies:
      - Wheeled bases on the OptiOdom sessions: base_results.md
      - What the IPA UR10 data show: ur10_findings.md
      - The IPA UR10 files: ipa_notes.md
      - The reduced-error-model paper reproduced: reduced_error_model/README.md
      - The Sweeper simulated: sweeper/README.md
  - Tools and installing: tools.md
  - Papers: papers.md
