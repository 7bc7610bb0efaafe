site_name: ikpipe
site_description: Learned inverse kinematics, from the 2007 WAM–Titan II thesis to a real-time controller
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - tables
  - admonition
  - toc: {permalink: true}
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
nav:
  - Home: index.md
  - Method: method.md
  - Robots and regions: robots.md
  - Families: families.md
  - Pipeline and presets: pipeline.md
  - Evaluation: evaluation.md
  - MLflow: mlflow.md
  - Export and C API: export.md
  - Physics loop: simulation.md
  - Results: results/index.md
  - Reading the results: discussion.md
  - Performance: performance.md
  - Guarantees and tests: guarantees.md
  - Architecture: architecture.md
  - API reference: api.md
