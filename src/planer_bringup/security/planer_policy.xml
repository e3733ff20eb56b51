<?xml version="1.0" encoding="UTF-8"?>
<!-- SROS2 access-control policy of the planing machine graph (one enclave per node).
     Build a keystore from it: see the README, "Security on a ROS install". With ROS_SECURITY_STRATEGY=Enforce
     only lqg_controller can publish /spindle/command and only runout_reference and runout_corrector can
     publish /spindle/runout_reference. zero_controller, replay and the monitoring commands have no enclave
     here: give them one in a policy of their own for open-loop runs or replays. -->
<policy version="0.2.0">
  <enclaves>
    <!-- spindle_plant: the driver (simulated or hardware): the only one to publish samples -->
    <enclave path="/planer/spindle_plant">
      <profiles>
        <profile ns="/" node="spindle_plant">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
          <!-- managed node (lifecycle): its state services and transition events -->
          <services reply="ALLOW">
            <service>~get_state</service>
            <service>~change_state</service>
            <service>~get_available_states</service>
            <service>~get_available_transitions</service>
            <service>~get_transition_graph</service>
          </services>
          <topics publish="ALLOW">
            <topic>~transition_event</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>spindle/sample</topic>
            <topic>feed/sample</topic>
            <topic>surface/ground_truth</topic>
            <topic>surface/ground_truth_quality</topic>
            <topic>diagnostics</topic>
            <topic>clock</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>spindle/command</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- lqg_controller: the one commander: the only enclave allowed to publish actuator commands -->
    <enclave path="/planer/lqg_controller">
      <profiles>
        <profile ns="/" node="lqg_controller">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
          <!-- managed node (lifecycle): its state services and transition events -->
          <services reply="ALLOW">
            <service>~get_state</service>
            <service>~change_state</service>
            <service>~get_available_states</service>
            <service>~get_available_transitions</service>
            <service>~get_transition_graph</service>
          </services>
          <topics publish="ALLOW">
            <topic>~transition_event</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>spindle/command</topic>
            <topic>spindle/controller_status</topic>
            <topic>diagnostics</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>spindle/sample</topic>
            <topic>spindle/runout_reference</topic>
          </topics>
          <services request="ALLOW">
            <service>/spindle_plant/get_parameters</service>
          </services>
          <!-- the Identify action, served by the controller node itself -->
          <actions execute="ALLOW">
            <action>spindle/identify</action>
          </actions>
          <!-- use_sim_time: the plant's time on /clock -->
          <topics subscribe="ALLOW">
            <topic>clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- runout_reference: static run-outs: one of the two reference publishers -->
    <enclave path="/planer/runout_reference">
      <profiles>
        <profile ns="/" node="runout_reference">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
          <topics publish="ALLOW">
            <topic>spindle/runout_reference</topic>
            <topic>diagnostics</topic>
          </topics>
          <!-- the newest revision on the topic: a parameter change publishes one newer than any -->
          <topics subscribe="ALLOW">
            <topic>spindle/runout_reference</topic>
          </topics>
          <!-- use_sim_time: the plant's time on /clock -->
          <topics subscribe="ALLOW">
            <topic>clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- runout_corrector: vision secondary loop: the other reference publisher -->
    <enclave path="/planer/runout_corrector">
      <profiles>
        <profile ns="/" node="runout_corrector">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
          <topics publish="ALLOW">
            <topic>spindle/runout_reference</topic>
            <topic>diagnostics</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>spindle/runout_reference</topic>
            <topic>surface/quality</topic>
            <topic>spindle/controller_status</topic>
            <topic>spindle/sample</topic>
            <topic>feed/sample</topic>
          </topics>
          <!-- use_sim_time: the plant's time on /clock -->
          <topics subscribe="ALLOW">
            <topic>clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- dps_camera: photometric frames -->
    <enclave path="/planer/dps_camera">
      <profiles>
        <profile ns="/" node="dps_camera">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
          <!-- managed node (lifecycle): its state services and transition events -->
          <services reply="ALLOW">
            <service>~get_state</service>
            <service>~change_state</service>
            <service>~get_available_states</service>
            <service>~get_available_transitions</service>
            <service>~get_transition_graph</service>
          </services>
          <topics publish="ALLOW">
            <topic>~transition_event</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>camera/frame</topic>
            <topic>camera/image_raw</topic>
            <topic>camera/camera_info</topic>
            <topic>diagnostics</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>feed/sample</topic>
            <topic>surface/ground_truth</topic>
          </topics>
          <!-- use_sim_time: the plant's time on /clock -->
          <topics subscribe="ALLOW">
            <topic>clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- dps_pipeline: frames to profiles and cuttermark quality -->
    <enclave path="/planer/dps_pipeline">
      <profiles>
        <profile ns="/" node="dps_pipeline">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
          <topics publish="ALLOW">
            <topic>surface/measured</topic>
            <topic>surface/quality</topic>
            <topic>diagnostics</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>camera/frame</topic>
            <topic>feed/sample</topic>
            <topic>spindle/sample</topic>
            <topic>surface/ground_truth</topic>
          </topics>
          <!-- use_sim_time: the plant's time on /clock -->
          <topics subscribe="ALLOW">
            <topic>clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- defect_classifier: profile to vibration diagnosis -->
    <enclave path="/planer/defect_classifier">
      <profiles>
        <profile ns="/" node="defect_classifier">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
          <topics publish="ALLOW">
            <topic>surface/diagnosis</topic>
            <topic>diagnostics</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>surface/measured</topic>
            <topic>surface/ground_truth</topic>
            <topic>surface/quality</topic>
            <topic>spindle/sample</topic>
            <topic>spindle/controller_status</topic>
            <topic>spindle/runout_reference</topic>
          </topics>
          <!-- use_sim_time: the plant's time on /clock -->
          <topics subscribe="ALLOW">
            <topic>clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- machine_frames: the machine's fixed frames on /tf_static (tf2's topic, absolute) -->
    <enclave path="/planer/machine_frames">
      <profiles>
        <profile ns="/" node="machine_frames">
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>rosout</topic>
            <topic>/tf_static</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
