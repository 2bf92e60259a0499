# The shared data volume: catalog and index (read by every worker), the dataset (written by every
# worker, read by the API) and users' guide images. Many pods mount it at once: ReadWriteMany
# (NFS, CephFS, a cloud file store).
apiVersion: v1
kind: PersistentVolumeClaim
metadata: { name: imaginarium-data }
spec:
  accessModes: [ReadWriteMany]
  resources: { requests: { storage: 200Gi } }
---
# Perception models and their imaginarium.toml (deploy/imaginarium.toml), for workers that take
# plain RGB guides: written once, mounted read-only by every GPU worker.
apiVersion: v1
kind: PersistentVolumeClaim
metadata: { name: imaginarium-models }
spec:
  accessModes: [ReadOnlyMany]
  resources: { requests: { storage: 20Gi } }
