mcap: false
rerun: true
