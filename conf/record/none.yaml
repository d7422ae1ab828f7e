mcap: false
rerun: false
