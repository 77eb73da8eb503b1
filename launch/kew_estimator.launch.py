# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Launch the estimator as a managed node beside the vehicle's other nodes.

    ros2 launch kew_estimator kew_estimator.launch.py \
        params_file:=/path/to/vehicle.yaml namespace:=veh1 autostart:=false use_sim_time:=false

Arguments: ``params_file`` (default: the installed ``config/reference.yaml``),
``namespace`` (default none: the ICD's topic names), ``autostart`` (default true:
configure and activate at start; false leaves the node unconfigured for a lifecycle
manager) and ``use_sim_time`` (default false; true with ``kew-estimator play --clock``).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import LifecycleNode
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'kew_estimator'
#: the executable ``ros2 run kew_estimator node`` runs (setup.py installs it)
EXECUTABLE = 'node'
#: the parameter file used when none is given, under the package's share folder
DEFAULT_PARAMS = ('config', 'reference.yaml')


def generate_launch_description() -> LaunchDescription:
    """Return the launch description: four arguments and the managed node."""
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    autostart = LaunchConfiguration('autostart')
    use_sim_time = LaunchConfiguration('use_sim_time')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), *DEFAULT_PARAMS]),
            description='ROS 2 parameter file (ICD section 6), keyed /**'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node and its topics'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='configure and activate at start'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='take the time from /clock'),
        LifecycleNode(
            package=PACKAGE, executable=EXECUTABLE, name=PACKAGE, namespace=namespace,
            output='screen', emulate_tty=True,
            # the launch values override the file's node.autostart and use_sim_time
            parameters=[params_file, {'node.autostart': autostart,
                                      'use_sim_time': use_sim_time}]),
    ])
