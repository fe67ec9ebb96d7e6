"""The two ``train`` commands share one shell (cli/_common._run_trainer): the same checks of
--config / --resume / --out and one-line errors with the same exit statuses."""

import pytest

from torch_awft.cli import train_fmap, train_triplet

COMMANDS = [train_fmap.main, train_triplet.main]


@pytest.mark.parametrize("main", COMMANDS)
@pytest.mark.parametrize("argv, message", [
    ([], "--config is required"),
    (["--resume"], "--resume without --config needs --out"),
])
def test_missing_config_is_a_usage_error(main, argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


@pytest.mark.parametrize("main", COMMANDS)
def test_a_missing_config_file_is_one_line(main, tmp_path, capsys):
    status = main(["--config", str(tmp_path / "absent.yaml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status in (1, 2)
    assert err.startswith("error: ") and err.count("\n") == 1 and "absent.yaml" in err
    assert not (tmp_path / "o").exists()


def test_export_of_a_foreign_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "not_a_checkpoint.pt"
    bad.write_bytes(b"garbage")
    assert train_fmap.main(["--export", str(bad), "--to", str(tmp_path / "m.pt")]) in (1, 2)
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert not (tmp_path / "m.pt").exists()
