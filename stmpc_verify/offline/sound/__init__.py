"""The sound engine of the offline side: outward-rounded interval evaluation of CasADi
graphs (:mod:`.interval_np`, batched numpy; :mod:`.interval_mp`, the mpmath reference used
as the test oracle) and the branch-and-bound driver (docs/sound-bounds.md,
docs/sound-region.md)."""
