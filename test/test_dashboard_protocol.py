"""The Foxglove WebSocket protocol as plain data: messages, client sessions, bad input (no sockets)."""

import json

import pytest
from websockets.frames import Frame, Opcode
from websockets.protocol import State
from websockets.client import ClientProtocol
from websockets.uri import parse_uri

from fault_monitor.dashboards import foxglove_protocol as fp
from fault_monitor.dashboards.fanout import binary_frame_header
from fault_monitor.ros.msg_types import message_definition


@pytest.fixture
def session():
    return fp.ClientSession(lambda channel_id: channel_id in (1, 2, 3))


def test_channel_advertisement_carries_ros2msg_schema_and_cdr():
    definition = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    channel = fp.Channel(4, "/fault_label", "diagnostic_msgs/msg/DiagnosticArray", definition)
    message = json.loads(fp.advertise([channel]))
    assert message == {"op": "advertise", "channels": [{
        "id": 4, "topic": "/fault_label", "encoding": "cdr", "schemaName": "diagnostic_msgs/msg/DiagnosticArray",
        "schema": definition, "schemaEncoding": "ros2msg"}]}
    assert json.loads(fp.unadvertise([4])) == {"op": "unadvertise", "channelIds": [4]}
    info = json.loads(fp.server_info("fault_monitor", "17"))
    assert info["op"] == "serverInfo" and info["capabilities"] == [] and info["sessionId"] == "17"


def test_message_data_layout_is_the_spec_s():
    frame = fp.message_data(7, 1_700_000_000_123_456_789, b"\x00\x01\x00\x00payload")
    assert frame[0] == 0x01
    assert int.from_bytes(frame[1:5], "little") == 7
    assert int.from_bytes(frame[5:13], "little") == 1_700_000_000_123_456_789
    assert frame[13:] == b"\x00\x01\x00\x00payload"
    assert fp.parse_message_data(frame) == (7, 1_700_000_000_123_456_789, b"\x00\x01\x00\x00payload")
    with pytest.raises(ValueError):
        fp.parse_message_data(b"\x02" + bytes(12))


@pytest.mark.parametrize("length", [0, 125, 126, 65535, 65536])
def test_hand_built_binary_frames_parse_as_rfc6455_frames(length):
    # a real client-side protocol (websockets' sans-I/O) must read our unmasked server frames
    client = ClientProtocol(parse_uri("ws://127.0.0.1/"), state=State.OPEN, max_size=None)
    payload = bytes(range(256)) * (length // 256) + bytes(length % 256)
    client.receive_data(binary_frame_header(len(payload)) + payload)
    [event] = client.events_received()
    assert isinstance(event, Frame) and event.opcode is Opcode.BINARY and event.fin and event.data == payload


def test_subscribe_and_unsubscribe(session):
    outcome = session.handle_text(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": 0, "channelId": 1}, {"id": 5, "channelId": 3}]}))
    assert outcome.subscribed == [1, 3] and outcome.replies == [] and outcome.problems == []
    assert session.subscription_for(3) == 5 and session.channels == {1, 3}
    outcome = session.handle_text(json.dumps({"op": "unsubscribe", "subscriptionIds": [0]}))
    assert outcome.unsubscribed == [1] and session.channels == {3}
    assert session.close() == [3] and session.channels == set()


def test_subscribing_to_an_unknown_channel_is_refused_with_an_error_status(session):
    outcome = session.handle_text(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": 0, "channelId": 99}, {"id": 1, "channelId": 2}]}))
    assert outcome.subscribed == [2]  # the good entry still counts
    [reply] = outcome.replies
    assert json.loads(reply) == {"op": "status", "level": 2, "message": "subscribe: channel 99 is not advertised"}
    assert session.problem_count == 1


def test_reused_subscription_ids_and_channels_are_refused(session):
    session.handle_text(json.dumps({"op": "subscribe", "subscriptions": [{"id": 0, "channelId": 1}]}))
    again = session.handle_text(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": 0, "channelId": 2}, {"id": 1, "channelId": 1}]}))
    assert again.subscribed == []
    assert "subscription id 0 is already in use" in again.problems[0]
    assert "channel 1 is already subscribed" in again.problems[1]


@pytest.mark.parametrize("text, expected", [
    ("{not json", "not JSON"),
    ("[1, 2]", "not a JSON object"),
    ('{"subscriptions": []}', "not a JSON object with a string 'op'"),
    ('{"op": 3}', "not a JSON object with a string 'op'"),
    ('{"op": "dance"}', "unknown op 'dance'"),
    ('{"op": "subscribe", "subscriptions": {"id": 1}}', "must be a list"),
    ('{"op": "subscribe", "subscriptions": [{"id": true, "channelId": 1}]}', "unsigned 32-bit"),
    ('{"op": "subscribe", "subscriptions": [{"id": -1, "channelId": 1}]}', "unsigned 32-bit"),
    ('{"op": "subscribe", "subscriptions": [{"id": 4294967296, "channelId": 1}]}', "unsigned 32-bit"),
    ('{"op": "subscribe", "subscriptions": [7]}', "unsigned 32-bit"),
    ('{"op": "unsubscribe", "subscriptionIds": 3}', "must be a list"),
    ('{"op": "unsubscribe", "subscriptionIds": [42, [1]]}', "no subscription 42"),
    ('{"op": "advertise", "channels": []}', "'clientPublish' capability"),
    ('{"op": "getParameters", "parameterNames": []}', "'parameters' capability"),
    ('{"op": "fetchAsset", "uri": "x", "requestId": 1}', "'assets' capability"),
])
def test_bad_text_messages_get_a_status_reply_and_are_counted(session, text, expected):
    outcome = session.handle_text(text)
    assert outcome.subscribed == outcome.unsubscribed == []
    assert outcome.problems and expected in outcome.problems[0]
    reply = json.loads(outcome.replies[0])
    assert reply["op"] == "status" and reply["level"] in (1, 2) and expected in reply["message"]
    assert session.problem_count == len(outcome.problems)


@pytest.mark.parametrize("data, expected", [
    (b"", "empty binary message"),
    (b"\x01\x00\x00\x00\x00hello", "'clientPublish' capability"),
    (b"\x02" + bytes(12), "'services' capability"),
    (b"\xffjunk", "unknown binary opcode 0xff"),
])
def test_bad_binary_messages_get_a_status_reply(session, data, expected):
    outcome = session.handle_binary(data)
    assert expected in outcome.problems[0] and expected in json.loads(outcome.replies[0])["message"]


def test_a_removed_channel_drops_its_subscription(session):
    session.handle_text(json.dumps({"op": "subscribe", "subscriptions": [{"id": 9, "channelId": 2}]}))
    session.drop_channel(2)
    assert session.subscriptions == {} and session.subscription_for(2) is None
    outcome = session.handle_text(json.dumps({"op": "unsubscribe", "subscriptionIds": [9]}))
    assert outcome.unsubscribed == [] and "no subscription 9" in outcome.problems[0]
