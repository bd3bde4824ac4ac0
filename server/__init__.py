"""The DexPrefs API process: labeling pages, REST API, SQL storage. Never imports torch or MuJoCo."""
