from tricopter_gcs.cli.main import entrypoint

entrypoint()
