"""The names of a run's annotation topics, one camera or several."""

from __future__ import annotations

import pytest


def test_camera_topic_names_are_ros_names_and_never_collide():
    from otas_logs.errors import UsageError
    from otas_logs.formats.annotated import camera_keys, camera_segment, camera_topics
    from otas_logs.stages.prompting import PromptClass, PromptSet

    assert camera_segment("/zed/zed_node") == "zed/zed_node"
    assert camera_segment("/") == "camera"
    assert camera_segment("/3d cam/front-left") == "c_3d_cam/front_left"
    assert camera_keys(["/a/b", "/a_b", "/"]) == {"/a/b": "a_b", "/a_b": "a_b_2", "/": "camera"}
    prompts = PromptSet((PromptClass("road", ("road",), (), 0.5, (1, 2, 3)),))
    one = camera_topics(prompts, ["/camera"])
    assert one["/camera"].mask("road") == "/otas/road/mask" and one["/camera"].tokens == "/otas/tokens"
    two = camera_topics(prompts, ["/front", "/rear"])
    assert two["/rear"].mask("road") == "/otas/rear/road/mask"
    assert (
        two["/rear"].overlay == "/otas/rear/overlay/compressed"
        and two["/front"].tokens == "/otas/front/tokens"
    )
    with pytest.raises(UsageError, match="cameras /a b and /a_b would both write /otas/a_b/road/mask"):
        camera_topics(prompts, ["/a b", "/a_b"])
