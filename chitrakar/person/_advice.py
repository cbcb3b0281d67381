"""What the person stage's errors advise (:attr:`chitrakar.errors.ChitrakarError.advice`:
``{param}`` fields, which each front end names its way)."""

#: For a photo in which no person is found.
KEEP_ALL = "use {segmenter} none {allow_no_face} to draw the whole photo"
#: For a person (``person``) that is not in the photo.
SEE_PEOPLE = "see chitrakar people PHOTO"
