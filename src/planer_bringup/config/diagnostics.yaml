# diagnostic_aggregator's analyzers for the machine: /diagnostics grouped into /diagnostics_agg.
#   ros2 run diagnostic_aggregator aggregator_node --ros-args --params-file .../config/diagnostics.yaml
# Status names are "<node>: <task>" (planer_tools.diagnostics.status_name); the spindle's driver and
# controller both report hardware_id "active-spindle" (diagnostics.SPINDLE_HARDWARE_ID). A node missing for
# `timeout` seconds shows STALE. Not a machine parameter file: give it to the aggregator only.
analyzers:
  ros__parameters:
    path: Planer
    pub_rate: 1.0
    spindle:
      type: diagnostic_aggregator/AnalyzerGroup
      path: Spindle
      analyzers:
        driver:                      # the simulated machine, a hardware driver or a replay
          type: diagnostic_aggregator/GenericAnalyzer
          path: Driver
          startswith: ['spindle_plant: ', 'replay: ']
          timeout: 3.0
        controller:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Controller
          startswith: ['lqg_controller: ', 'zero_controller: ']
          timeout: 3.0
        reference:                   # the knives' run-outs: static and from the vision loop
          type: diagnostic_aggregator/GenericAnalyzer
          path: Reference
          startswith: ['runout_reference: ', 'runout_corrector: ']
          timeout: 3.0
    vision:
      type: diagnostic_aggregator/AnalyzerGroup
      path: Vision
      analyzers:
        camera:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Camera
          startswith: ['dps_camera: ']
          timeout: 3.0
        pipeline:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Pipeline
          startswith: ['dps_pipeline: ']
          timeout: 5.0
    diagnosis:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Diagnosis
      startswith: ['defect_classifier: ']
      timeout: 5.0
