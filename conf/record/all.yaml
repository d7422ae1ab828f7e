mcap: true
rerun: true
