"""The Fast DDS large-message profile: installed, well-formed, and given to the supervised graph."""

import xml.etree.ElementTree as ET

from ssm_vla_policy.graph import GraphOptions, build_graph
from ssm_vla_policy.launcher import process_specs
from ssm_vla_policy.transport import keep_large_buffers_in_heap, large_message_profile

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_profile_has_a_large_shared_memory_segment_and_udp_and_no_builtin_transports():
    root = ET.parse(large_message_profile()).getroot()
    descriptors = {d.findtext("f:type", namespaces=NS): d for d in root.iterfind(".//f:transport_descriptor", NS)}
    assert set(descriptors) == {"SHM", "UDPv4"}
    assert descriptors["SHM"].findtext("f:segment_size", namespaces=NS) == "33554432"
    assert descriptors["SHM"].findtext("f:maxMessageSize", namespaces=NS) == "16777216"
    participant = root.find("f:participant", NS)
    assert participant.get("is_default_profile") == "true"
    assert participant.findtext("f:rtps/f:useBuiltinTransports", namespaces=NS) == "false"
    assert len(participant.findall("f:rtps/f:userTransports/f:transport_id", NS)) == 2


def test_the_supervised_graph_gets_the_profile(tmp_path):
    specs = process_specs(build_graph(GraphOptions(profile="sim")), tmp_path, environ={})
    assert {s.env["FASTRTPS_DEFAULT_PROFILES_FILE"] for s in specs} == {str(large_message_profile())}


def test_a_profile_the_user_chose_is_kept(tmp_path):
    specs = process_specs(build_graph(), tmp_path, environ={"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"})
    assert all(s.env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml" for s in specs)


def test_large_buffers_can_be_kept_in_the_heap():
    assert keep_large_buffers_in_heap() is True  # glibc (Debian): mallopt accepted both settings
