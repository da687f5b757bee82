from vtxo_validate.cli import entry

entry()
