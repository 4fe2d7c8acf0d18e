"""ROS parameter descriptors of the utility server's parameter table.

Each :class:`~graph_opt.ros.parameters.ParameterSpec` becomes the
``rcl_interfaces/ParameterDescriptor`` the node declares it with (description, constraints,
read-only, integer or floating-point range).
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from graph_opt.ros.parameters import ParameterSpec


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a :class:`~graph_opt.ros.settings.ParameterSpec`."""
    result = ParameterDescriptor(
        name=spec.name,
        description=spec.description,
        additional_constraints=spec.constraints,
        read_only=spec.read_only,
        # A double (or double array) given as an integer (node_spacing:=2) is accepted: the
        # type is checked, and ints converted, by settings_from_parameters.
        dynamic_typing=spec.is_floating,
    )
    if spec.limits is not None:
        low, high = spec.limits
        if isinstance(spec.default, int) and not isinstance(spec.default, bool):
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            result.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
            ]
    return result
