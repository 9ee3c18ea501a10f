"""How a recording's channels become MCAP topics, and the protobuf schemas that describe them.

Every recorder channel (one float per control step) lands in exactly one *row topic*, as one
``double`` field of a flat protobuf message, so Foxglove's plot panel can address it by path
(``/aero/state.theta``). The grouping is by name (see :data:`TOPIC_RULES`):

=====================  ===================================================  ========================
topic                  channels                                             field name
=====================  ===================================================  ========================
``/aero/state``        ``t``, true ``theta psi theta_dot psi_dot``,          the channel name
                       measured ``meas_*``
``/aero/reference``    ``ref_*``                                            the channel name
``/aero/error``        ``err_*``                                            the channel name
``/aero/voltage``      ``v_cmd_*`` (commanded), ``v_*`` (applied)            the channel name
``/aero/disturbance``  ``dist_*``                                           the channel name
``/aero/controller``   ``ctrl.<name>`` (controller internals)               ``<name>``
``/aero/link``         ``link.<name>`` (MAVLink timing)                     ``<name>``
``/aero/<prefix>``     any other ``<prefix>.<name>``                        ``<name>``
``/aero/other``        any other bare name                                  the channel name
=====================  ===================================================  ========================

A field name is the channel's name made into a protobuf identifier; the exact channel names, in
field order, are kept in the MCAP channel's metadata (:data:`CHANNELS_KEY`), so a log reads back
into the same :class:`twin.core.recording.Recording` whatever the names were.

The encoding of a row topic is written by hand, not by the protobuf runtime, because it has to cost
about a microsecond per step (see :mod:`twin.io.log.chunks`): field ``i`` (1-based) is the tag varint
``(i << 3) | 1`` (wire type 1, 64-bit) followed by the little-endian IEEE-754 double, every field
present, in field-number order. That is what the protobuf runtime itself writes for such a message
(except that it leaves out fields equal to +0.0, which proto3 allows either way), so any protobuf
decoder, Foxglove's included, reads it; the tests decode every message with the protobuf runtime
against the schema stored in the file.

The Foxglove well-known schemas (``foxglove.FrameTransforms``, ``foxglove.Log``,
``foxglove.SceneUpdate``) are taken from the ``foxglove-schemas-protobuf`` package, never retyped.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from google.protobuf import descriptor_pb2

#: Key of the MCAP channel metadata entry that lists the recorder channels of a row topic, in
#: field order, as a JSON array of strings.
CHANNELS_KEY = "aero_twin.channels"

#: Protobuf package of the row-topic messages.
PROTO_PACKAGE = "aero_twin"

#: Ordered rules: (regular expression on the channel name, topic, message name). The first match
#: wins; a rule whose pattern has a group strips everything but the group to form the field name.
TOPIC_RULES: tuple[tuple[str, str, str], ...] = (
    (r"t|(?:meas_)?(?:theta|psi)(?:_dot)?", "/aero/state", "State"),
    (r"ref_.*", "/aero/reference", "Reference"),
    (r"err_.*", "/aero/error", "Error"),
    (r"v_.*", "/aero/voltage", "Voltage"),
    (r"dist_.*", "/aero/disturbance", "Disturbance"),
    (r"ctrl\.(.+)", "/aero/controller", "Controller"),
    (r"link\.(.+)", "/aero/link", "Link"),
)

#: Topic of channels that match no rule and have no dotted prefix.
OTHER_TOPIC = ("/aero/other", "Other")

#: The three proto3 wire-type-1 tag lengths we use: field numbers 1-15 take one byte, 16-2047 two.
_MAX_FIELDS = 2047


@dataclass(frozen=True)
class RowTopic:
    """One row topic: its name, message type and which recorder channels it carries.

    Attributes
    ----------
    topic : str
        MCAP topic, e.g. ``/aero/state``.
    message : str
        Fully qualified protobuf message name, e.g. ``aero_twin.State``.
    channels : tuple of str
        Recorder channel names, in field order (field number = position + 1).
    columns : tuple of int
        Index of each of those channels in the recorder's row.
    fields : tuple of str
        Protobuf field names (identifiers made from the channel names).
    """

    topic: str
    message: str
    channels: tuple
    columns: tuple
    fields: tuple

    def schema_data(self) -> bytes:
        """A serialized ``FileDescriptorSet`` describing :attr:`message` (MCAP protobuf schema data)."""
        return flat_double_schema(self.message, self.fields)


def _identifier(name: str) -> str:
    """``name`` made into a protobuf field identifier (letters, digits, underscores; no leading digit)."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not ident or ident[0].isdigit():
        ident = "_" + ident
    return ident


def _camel(prefix: str) -> str:
    parts = [p for p in re.split(r"[^A-Za-z0-9]", prefix) if p]
    name = "".join(p[:1].upper() + p[1:] for p in parts) or "Other"
    return name if not name[0].isdigit() else "T" + name


def place(channel: str) -> tuple[str, str, str]:
    """Where one channel goes: ``(topic, message name, field name)``.

    Parameters
    ----------
    channel : str
        A recorder channel name such as ``theta``, ``ctrl.k_p1`` or ``link.rtt``.
    """
    for pattern, topic, message in TOPIC_RULES:
        m = re.fullmatch(pattern, channel)
        if m:
            field = m.group(1) if m.groups() else channel
            return topic, message, _identifier(field)
    if "." in channel:
        prefix, rest = channel.split(".", 1)
        return f"/aero/{_identifier(prefix).lower()}", _camel(prefix), _identifier(rest)
    return OTHER_TOPIC[0], OTHER_TOPIC[1], _identifier(channel)


def row_topics(channels) -> list[RowTopic]:
    """Group a recorder's channels into row topics, in order of first appearance.

    Parameters
    ----------
    channels : sequence of str
        The channel names handed to ``Recorder.begin``, in row order.

    Raises
    ------
    ValueError
        If the channel names are not unique, or a topic would get more than 2047 fields.
    """
    channels = list(channels)
    if len(set(channels)) != len(channels):
        raise ValueError(f"recorder channel names are not unique: {channels}")
    groups: dict[str, dict] = {}
    for col, name in enumerate(channels):
        topic, message, field = place(name)
        g = groups.setdefault(topic, {"message": message, "channels": [], "columns": [], "fields": []})
        base, k = field, 2
        while field in g["fields"]:  # two names that sanitize alike: keep both, numbered
            field, k = f"{base}_{k}", k + 1
        g["channels"].append(name)
        g["columns"].append(col)
        g["fields"].append(field)
    out = []
    for topic, g in groups.items():
        if len(g["fields"]) > _MAX_FIELDS:
            raise ValueError(f"topic {topic} would have {len(g['fields'])} fields (at most {_MAX_FIELDS})")
        out.append(RowTopic(topic, f"{PROTO_PACKAGE}.{g['message']}", tuple(g["channels"]),
                            tuple(g["columns"]), tuple(g["fields"])))
    return out


def flat_double_schema(full_name: str, fields) -> bytes:
    """A ``FileDescriptorSet`` for a proto3 message of ``double`` fields numbered 1, 2, ...

    Parameters
    ----------
    full_name : str
        ``package.Message``.
    fields : sequence of str
        Field names in field-number order.
    """
    package, _, message = full_name.rpartition(".")
    fdp = descriptor_pb2.FileDescriptorProto(name=f"{package.replace('.', '/')}/{message}.proto",
                                             package=package, syntax="proto3")
    msg = fdp.message_type.add(name=message)
    for number, name in enumerate(fields, start=1):
        msg.field.add(name=name, number=number, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                      label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL, json_name=_json_name(name))
    return descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()


def _json_name(name: str) -> str:
    """protoc's default JSON name: lowerCamelCase of the field name."""
    parts = name.split("_")
    return parts[0] + "".join(p[:1].upper() + p[1:] for p in parts[1:])


def tag_bytes(field_number: int) -> bytes:
    """The varint tag of a 64-bit (wire type 1) field: one byte for fields 1-15, two for 16-2047."""
    key = (field_number << 3) | 1
    out = bytearray()
    while True:
        byte = key & 0x7F
        key >>= 7
        if key:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def descriptor_set(message_descriptor) -> bytes:
    """A ``FileDescriptorSet`` holding the file of ``message_descriptor`` and every file it imports.

    Files come dependencies first, as MCAP's protobuf profile and Foxglove expect.
    """
    ordered, seen = [], set()

    def visit(fd):
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            visit(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        fd.CopyToProto(proto)
        ordered.append(proto)

    visit(message_descriptor.file)
    return descriptor_pb2.FileDescriptorSet(file=ordered).SerializeToString()
