"""ObjectUrl, as_location and is_url: which URLs are read, and that no credential is ever shown."""

from __future__ import annotations

from pathlib import Path

import pytest

from otas_logs.errors import UsageError
from otas_logs.storage.urls import ObjectUrl, as_location, is_url, local_path


@pytest.mark.parametrize(
    ("text", "protocol", "fs_path"),
    [
        ("s3://bucket/logs/run.mcap", "s3", "bucket/logs/run.mcap"),
        ("gs://bucket/logs/run.mcap", "gcs", "bucket/logs/run.mcap"),
        ("gcs://bucket/logs/run.mcap", "gcs", "bucket/logs/run.mcap"),
        ("S3://bucket/run.mcap", "s3", "bucket/run.mcap"),
        ("http://host:8080/logs/run.mcap", "http", "http://host:8080/logs/run.mcap"),
        ("https://host/logs/run.mcap", "https", "https://host/logs/run.mcap"),
    ],
)
def test_known_schemes_become_object_urls(text, protocol, fs_path):
    location = as_location(text)
    assert isinstance(location, ObjectUrl)
    assert location.url == text
    assert location.protocol == protocol
    assert location.fs_path == fs_path
    assert is_url(text) and is_url(location)


@pytest.mark.parametrize(
    "text", ["ftp://host/run.mcap", "file:///tmp/run.mcap", "azure://container/run.mcap"]
)
def test_an_unknown_scheme_is_refused_naming_it(text):
    with pytest.raises(UsageError, match=f"scheme {text.split(':')[0]}://"):
        as_location(text)


def test_a_url_without_bucket_or_host_is_refused():
    with pytest.raises(UsageError, match="no bucket or host"):
        as_location("s3:///key.mcap")


@pytest.mark.parametrize(
    ("text", "secrets"),
    [
        ("s3://AKIAEXAMPLEKEY:wJalrXUtnFEMIsecret@bucket/k.mcap", ["AKIAEXAMPLEKEY", "wJalrXUtnFEMIsecret"]),
        ("https://someuser:hunter2pw@host/x.mcap", ["someuser", "hunter2pw"]),
        ("https://tokenonly@host/x.mcap", ["tokenonly"]),
        ("s3://AKIAEXAMPLEKEY:wJalrXUtnFEMIsecret@bucket/k.mcap?X-Amz-Signature=sigvalue", ["sigvalue"]),
        # an unknown scheme with credentials: refused for its scheme, still without them
        ("ftp://someuser:hunter2pw@host/x.mcap", ["someuser", "hunter2pw"]),
    ],
)
def test_credentials_in_a_url_are_refused_without_repeating_them(text, secrets):
    with pytest.raises(UsageError) as caught:
        as_location(text)
    message = str(caught.value)
    assert "host" in message or "bucket" in message  # it does say which URL
    for secret in secrets:
        assert secret not in message
        assert secret not in repr(caught.value)


PRESIGNED = (
    "https://bucket.s3.amazonaws.com/logs/run.mcap"
    "?X-Amz-Algorithm=AWS4-HMAC-SHA256&X-Amz-Credential=AKIAPRESIGNED%2F20240101"
    "&X-Amz-Signature=0123456789abcdefdeadbeef&X-Amz-Expires=3600"
)


def test_presigned_query_values_are_hidden_when_shown_but_kept_for_fetching():
    url = as_location(PRESIGNED)
    assert isinstance(url, ObjectUrl)
    for shown in (str(url), repr(url), f"{url}", str([url])):
        assert "0123456789abcdefdeadbeef" not in shown
        assert "AKIAPRESIGNED" not in shown
        assert "X-Amz-Signature=***" in shown
        assert "X-Amz-Credential=***" in shown
        assert "bucket.s3.amazonaws.com/logs/run.mcap" in shown
    assert url.url == PRESIGNED
    assert url.fs_path == PRESIGNED  # the web is fetched by the whole URL, signature included
    # the path, not the query, names the object
    assert (url.name, url.stem, url.suffix, url.key) == ("run.mcap", "run", ".mcap", "/logs/run.mcap")


def test_a_url_without_query_is_shown_as_given():
    url = as_location("s3://bucket/logs/run.mcap")
    assert str(url) == "s3://bucket/logs/run.mcap"
    assert repr(url) == "ObjectUrl('s3://bucket/logs/run.mcap')"


def test_path_parts_of_an_object_url():
    url = as_location("s3://bucket/drives/day1/run_0.tar.gz")
    assert isinstance(url, ObjectUrl)
    assert url.name == "run_0.tar.gz"
    assert url.stem == "run_0.tar"
    assert url.suffix == ".gz"
    assert url.key == "/drives/day1/run_0.tar.gz"
    assert not url.is_prefix
    assert url.parent == ObjectUrl("s3://bucket/drives/day1/")
    assert url.parent.is_prefix
    assert url.parent.parent == ObjectUrl("s3://bucket/drives/")
    assert url.with_suffix(".mcap") == ObjectUrl("s3://bucket/drives/day1/run_0.tar.mcap")
    assert url.with_name("other.bag") == ObjectUrl("s3://bucket/drives/day1/other.bag")
    assert url.parent / "run_1.mcap" == ObjectUrl("s3://bucket/drives/day1/run_1.mcap")
    # a slash on either side of the join is not doubled
    assert ObjectUrl("s3://bucket/run/") / "/part.mcap" == ObjectUrl("s3://bucket/run/part.mcap")
    assert (ObjectUrl("s3://bucket/run/") / "part.mcap").fs_path == "bucket/run/part.mcap"


def test_prefixes():
    for text in ("s3://bucket/run/", "s3://bucket", "s3://bucket/", "gs://bucket/a/b/"):
        url = as_location(text)
        assert isinstance(url, ObjectUrl)
        assert url.is_prefix, text
    folder = as_location("s3://bucket/run/")
    assert isinstance(folder, ObjectUrl)
    assert folder.name == "run"  # as a folder's name: without its trailing slash
    assert folder.parent == ObjectUrl("s3://bucket/")


def test_parent_of_a_presigned_url_drops_the_signature():
    url = as_location(PRESIGNED)
    assert isinstance(url, ObjectUrl)
    assert url.parent.url == "https://bucket.s3.amazonaws.com/logs/"
    assert url.with_suffix(".json").url == "https://bucket.s3.amazonaws.com/logs/run.json"


@pytest.mark.parametrize(
    "text", ["run.mcap", "logs/run.mcap", "/data/logs/run.mcap", "C:/logs/run.mcap", "s3:x"]
)
def test_local_paths_stay_paths(text):
    location = as_location(text)
    assert type(location) is type(Path(text))
    assert location == Path(text)
    assert not is_url(text)
    assert local_path(location) == Path(text)


def test_paths_and_object_urls_are_returned_as_they_are(tmp_path):
    assert as_location(tmp_path) is tmp_path
    url = ObjectUrl("s3://bucket/k.mcap")
    assert as_location(url) is url


def test_is_url_of_other_things():
    assert not is_url(Path("s3://bucket/k"))  # a Path is a path, whatever it is named
    assert not is_url(None)
    assert not is_url(b"s3://bucket/k")
    assert is_url("unknownscheme://x/y")  # written as a URL, even of a scheme that is not read


def test_local_path_refuses_a_url_without_showing_its_query():
    with pytest.raises(UsageError, match="local copy") as caught:
        local_path(ObjectUrl(PRESIGNED))
    assert "0123456789abcdefdeadbeef" not in str(caught.value)


def test_a_bare_query_token_is_hidden_too():
    url = as_location("https://host/x.mcap?sometokenvalue")
    assert "sometokenvalue" not in str(url)


def test_within_a_prefix_is_as_a_folder():
    run = ObjectUrl("s3://b/ds/run/")
    assert ObjectUrl("s3://b/ds/run/images/x.png").within(run)
    assert ObjectUrl("s3://b/ds/run").within(run)
    assert not ObjectUrl("s3://b/ds/run2/x.png").within(run)
    assert not ObjectUrl("s3://c/ds/run/x.png").within(run)
