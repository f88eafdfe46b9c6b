site_name: kinehull
site_description: Shape, body kinematics and motion from calibrated multi-camera silhouette and colour video
docs_dir: docs
site_dir: runs/site
strict: true
hooks:
  - docs/hooks/plugins_page.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [framework, plugins]
          options:
            show_source: false
            docstring_style: sphinx
            show_root_heading: true
            members_order: source
nav:
  - Home: index.md
  - The method: algorithm.md
  - Using it:
      - Tutorial: tutorial.md
      - Pipelines: pipelines.md
      - Python API: python_api.md
      - Comparing runs and sweeps: studies.md
      - Recording: recording.md
      - Errors: errors.md
  - Stages:
      - Studio: studio.md
      - Visual hull: hull.md
      - CSPs: csp.md
      - Aligner: aligner.md
      - Rigid temporal SFS: rigid_sfs.md
      - Segmentation: segmentation.md
      - Motion clustering, measured: motion_clustering.md
      - "The EM loop's convergence": em_convergence.md
      - Joints: joints.md
      - Body model: body_model.md
      - Tracking and mocap exports: tracking.md
      - "Tracker: lost limbs and bad input": tracker_recovery.md
      - Tracker speed: tracker_speed.md
      - Meshes and 4D hulls: meshes.md
      - Metrics as files: metrics_files.md
      - Calibration formats: calibration.md
      - Silhouettes from images and videos: silhouettes.md
      - Every stage variant: plugins_reference.md
  - Extending:
      - Writing a plugin: plugins.md
      - Helpers a stage uses: plugin_helpers.md
      - Architecture: architecture.md
      - Docs that run: contributing.md
  - Reference:
      - Python API: reference/api.md
      - Artifacts: reference/artifacts.md
      - Geometry: reference/geometry.md
  - Performance: performance.md
  - Dependencies: dependencies.md
exclude_docs: |
  hooks/
