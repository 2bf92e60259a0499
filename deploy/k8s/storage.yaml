# The shared data volume: catalog and index (read by every worker), the dataset (written by every
# worker, read by the API) and users' guide images. Many pods mount it at once: ReadWriteMany
# (NFS, CephFS, a cloud file store).
apiVersion: v1
kind: PersistentVolumeClaim
metadata: { name: imaginarium-data }
spec:
  accessModes: [ReadWriteMany]
  resources: { requests: { storage: 200Gi } }
