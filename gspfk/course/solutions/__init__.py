"""Reference solutions of the course's exercises, one module a lesson (``lesson01``, ...).

Try an exercise before you read its solution here: :func:`gspfk.course.show_solution` prints one.
"""
