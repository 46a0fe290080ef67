# Where data, caches and outputs live. Environment variables override the defaults.
data_dir: ${oc.env:RFMNET_DATA,data}
cache_dir: ${oc.env:RFMNET_CACHE,default}   # "default": ~/.cache/rfmnet/operators
output_dir: outputs
