site_name: pbvr
site_description: Particle-based volume rendering of large irregular volume meshes
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py
nav:
  - Home: index.md
  - User guide:
      - Command line: guide/cli.md
      - Python API: guide/api.md
      - Notebooks, PyVista, meshio: guide/notebooks.md
      - Viewer: guide/viewer.md
      - MPI: guide/mpi.md
      - Formats: guide/formats.md
  - Gallery: gallery.md
  - API reference: reference.md
  - Conventions: CONVENTIONS.md
  - Changelog: changelog.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [python]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            show_signature_annotations: true
            filters: ["!^_"]
